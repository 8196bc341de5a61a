:- module(garden, []).

/** <module> garden: a gardener, a well and two plants to water (a test domain)

The domain a new user writes, as tests/test_garden.py uses it: the gardener's cell and a
full watering can are latent (the image shows the gardener, 0.5 with an empty can and 1
with a full one); the well and the plants lie where the object vector says. fill (no
argument) fills the can at the well, pour(P) waters plant P with it. The environment is
garden_env.py beside this file; garden.toml names it and its actions (fill, pour).
*/

task(water_all, "Water both plants").
task(water_p1, "Water the first plant").

method(water_all, done, [watered(p1), watered(p2)], []).
method(water_all, water, [plant(P), \+ watered(P)], [water(P), water_all]).
method(water_p1, done, [watered(p1)], []).
method(water_p1, water, [\+ watered(p1)], [water(p1)]).
method(water(P), already, [watered(P)], []).
method(water(P), pour, [\+ watered(P), can_full], [pour(P)]).
method(water(P), fill_then_pour, [\+ watered(P), \+ can_full], [fill, pour(P)]).

% plant(P) is static: pour(well) is no grounding of pour/1 (docs/domains.md).
operator(fill, [\+ can_full], [], [can_full]).
operator(pour(P), [plant(P), can_full, \+ watered(P)], [can_full], [watered(P)]).

terminates(fill, [can_full]).
terminates(pour(P), [watered(P)]).

influence(any : [action, img:gardener_at(X)] +1> img:gardener_at(X)).
% The can fills where fill runs at the well, and empties where pour runs on a plant.
influence(fill : [action, at(well, L), img:gardener_at(L), img:can_full] +1> img:can_full).
influence(pour(P) : [action, at(P, L), img:gardener_at(L), img:can_full] +1> img:can_full).
influence(any : [action, plant(P), at(P, L), img:gardener_at(L), img:can_full, watered(P)]
                +1> watered(P)).
influence(fill : [img:can_full] -> reward).
influence(pour(P) : [watered(P)] -> reward).

latent(gardener_at(_)).
latent(can_full).

latent_field(cell(L, gardener_at(L), 7)).
latent_field(flag(can_full)).

static(plant(_)).
plant(p1).
plant(p2).

default_slots(1).

% The well, the two plants (each a cell; moved/1 never holds: nothing is carried), then
% whether each plant is watered.
observation_field(_Slots, Codec) :-
    member(Codec, [ cell(L0, at(well, L0), moved(well), 7),
                    cell(L1, at(p1, L1), moved(p1), 7),
                    cell(L2, at(p2, L2), moved(p2), 7),
                    flag(watered(p1)),
                    flag(watered(p2))
                  ]).
