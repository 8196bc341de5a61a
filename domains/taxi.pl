:- module(taxi, []).

/** <module> Hybrid taxi: what the planner, the abstraction reasoner and the agents know

Passengers p1, p2, ... wait at one of the four depots r, g, y, b and ride, one at a time, to
their destination depot. The taxi's position comes only from the image (latent); the
passengers' facts come from their phones (the object vector).

Facts (the vocabulary the environment emits in info["facts"]):

  - at(P, D)          passenger P waits at depot D;
  - in_taxi(P)        P rides in the taxi;
  - dest(P, D)        P's destination, while P is not yet delivered;
  - taxi_at(cell(R, C))   latent: the taxi's cell; only the image shows it.

A delivered passenger has left the episode: no fact mentions it.

Try, at the prompt of `make repl DOMAIN=taxi`:

    ?- htn_plan(taxi, [at(p1,r), dest(p1,g), at(p2,y), dest(p2,b)], [deliver_all], Plan).
    ?- option_relevant_literals(taxi, drop(p1), Literals).
*/

% --- tasks --------------------------------------------------------------------------------

%!  task(?Name, ?Description) is nondet.
task(deliver_all, "Deliver every passenger to its destination").

% --- HTN methods ----------------------------------------------------------------------------

%!  method(?Task, ?Name, ?Conditions, ?Subtasks) is nondet.
%
%   A passenger already aboard is delivered first; then each waiting passenger, in the
%   order of the facts, is picked up and dropped off.
method(deliver_all, all_delivered, [\+ at(_, _), \+ in_taxi(_)], []).
method(deliver_all, finish_ride, [in_taxi(P)], [drop(P), deliver_all]).
method(deliver_all, serve_next, [\+ in_taxi(_), at(P, _)], [pick(P), drop(P), deliver_all]).

% --- options ---------------------------------------------------------------------------------

%!  operator(?Option, ?Conditions, ?Deletes, ?Adds) is nondet.
operator(pick(P), [at(P, D), \+ in_taxi(_)], [at(P, D)], [in_taxi(P)]).
operator(drop(P), [in_taxi(P), dest(P, D)], [in_taxi(P), dest(P, D)], []).

%!  terminates(?Option, ?Conditions) is nondet.
%
%   beta(o): pick(P) ends once P is aboard; drop(P) once P has left the episode, which only
%   a delivery does (a drop elsewhere leaves P aboard).
terminates(pick(P), [in_taxi(P)]).
terminates(drop(P), [\+ in_taxi(P), \+ at(P, _)]).

% --- D-FOCI statements (paper eq. 2a-2f) -----------------------------------------------------

%!  influence(?Statement) is nondet.
influence(any : [action, img:taxi_at(X)] +1> img:taxi_at(X)).
influence(pick(P) : [action, in_taxi(P), at(P, _Y), img:taxi_at(_X)] +1> in_taxi(P)).
influence(pick(P) : [in_taxi(P)] -> reward).
influence(drop(P) : [at_dest(P)] -> reward).
influence(drop(P) : [at(P, _X), dest(P, _D), at_dest(P)] -> at_dest(P)).
influence(drop(P) : [action, img:taxi_at(_X), at(P, _Y), in_taxi(P)] +1> at(P, _K)).

% --- literals that are not vector entries ------------------------------------------------------

%!  latent(?Fact) is nondet.
%
%   Truths behind the img: literals: the option-termination check and the tests may read
%   them, an agent's input never does (training may use them to teach the grounding network).
latent(taxi_at(_)).

%!  latent_field(?Codec) is nondet.
%
%   How a grounding network reads the latent facts off the image: the taxi's cell, as
%   ((row+1)/8, (col+1)/8).
latent_field(cell(L, taxi_at(L), 8)).

%!  derived(?Literal, ?Conditions) is nondet.
derived(at_dest(P), [at(P, D), dest(P, D)]).

% --- observation vector ------------------------------------------------------------------------

%!  default_slots(?Slots) is det.
%
%   The vector has three passenger slots unless an episode has more passengers.
default_slots(3).

%!  observation_field(+Slots, -Codec) is multi.
%
%   Slot S (passenger p(S+1)) is 9 entries: where it waits (one-hot r, g, y, b, all zero
%   while it rides), whether it rides, and its destination (one-hot r, g, y, b). An absent or
%   delivered passenger's slot is all zeros.
observation_field(Slots, Codec) :-
    between(1, Slots, I),
    atom_concat(p, I, P),
    depots(Depots),
    member(Codec, [ one_hot(D1, Depots, at(P, D1)),
                    flag(in_taxi(P)),
                    one_hot(D2, Depots, dest(P, D2))
                  ]).

depots([r, g, y, b]).

% --- an example for the prompt -------------------------------------------------------------------

%!  example_state(?Task, ?Facts) is nondet.
example_state(deliver_all, [taxi_at(cell(3, 2)), at(p1, r), dest(p1, g), at(p2, y), dest(p2, b)]).
