:- module(office, []).

/** <module> The office world: what the planner, the abstraction reasoner and the agents know

A 9x9 office of four rooms (Icarte et al., ICML 2018, "Using reward machines for high-level
task specification"). The agent fetches the coffee and the mail and brings them to the
office; it may carry both. The agent's position comes only from the image (latent); the
positions of the coffee, the mail and the office come from the object vector. Walls and
decorations are fixed: the image shows them, and no fact names them.

Facts (the vocabulary the environment emits in info["facts"]):

  - at(T, cell(R, C))     the coffee, the mail or the office lies on cell (R, C);
  - holding(T)            the agent carries the coffee or the mail (it has no at/2 fact then);
  - delivered(T)          the coffee or the mail was brought to the office (no other fact);
  - agent_at(cell(R, C))  latent: the agent's cell; only the image shows it.

Walking into the office delivers whatever the agent carries.

Try, at the prompt of `make repl DOMAIN=office`:

    ?- htn_plan(office, [at(coffee, cell(1,2)), at(mail, cell(7,6)), at(office, cell(5,1))],
                [deliver_both], Plan).
    ?- option_relevant_literals(office, go_to(coffee), Literals).
*/

% --- tasks ---------------------------------------------------------------------------------

%!  task(?Name, ?Description) is nondet.
task(deliver_coffee, "Bring the coffee to the office").
task(deliver_mail, "Bring the mail to the office").
task(deliver_both, "Bring the coffee and the mail to the office").

% --- HTN methods ----------------------------------------------------------------------------

%!  method(?Task, ?Name, ?Conditions, ?Subtasks) is nondet.
%
%   Fetch what is still to be delivered, then walk into the office once; fetch(T) of an item
%   already carried or delivered is done at once.
method(deliver_coffee, delivered, [delivered(coffee)], []).
method(deliver_coffee, bring, [\+ delivered(coffee)], [fetch(coffee), go_to(office)]).

method(deliver_mail, delivered, [delivered(mail)], []).
method(deliver_mail, bring, [\+ delivered(mail)], [fetch(mail), go_to(office)]).

method(deliver_both, delivered, [delivered(coffee), delivered(mail)], []).
method(deliver_both, bring, [\+ (delivered(coffee), delivered(mail))],
       [fetch(coffee), fetch(mail), go_to(office)]).
% Other ways, after the first: the planner tries methods in file order, so its first plan
% stays the one above, and --plan-choice learned ranks them all (hdreprel.agents.plans): the
% mail first, or each in a trip of its own.
method(deliver_both, bring_mail_first, [\+ (delivered(coffee), delivered(mail))],
       [fetch(mail), fetch(coffee), go_to(office)]).
method(deliver_both, in_turn, [\+ (delivered(coffee), delivered(mail))],
       [deliver_coffee, deliver_mail]).
method(deliver_both, in_turn_mail_first, [\+ (delivered(coffee), delivered(mail))],
       [deliver_mail, deliver_coffee]).

method(fetch(T), in_hand, [holding(T)], []).
method(fetch(T), done, [delivered(T)], []).
method(fetch(T), pick_up, [at(T, _)], [go_to(T), pick(T)]).

% --- options ---------------------------------------------------------------------------------

%!  operator(?Option, ?Conditions, ?Deletes, ?Adds) is nondet.
%
%   The planner's model of the options. Walls never block a go_to for good (every floor cell
%   is reachable), so go_to(X) needs only X on the map. pick(X) applies only where the agent
%   stands on X: its abstraction cannot see the agent, so the plan must bring it there, and a
%   pick that wanders off has failed and is replanned. That reaching the office delivers what
%   the agent carries is not modelled: no plan goes on after it, and a replan starts from the
%   facts the environment reports.
operator(go_to(X), [at(X, L)], [agent_at(_)], [agent_at(L)]).
operator(pick(X), [holdable(X), \+ holding(X), at(X, L), agent_at(L)],
         [at(X, L)], [holding(X)]).

%!  terminates(?Option, ?Conditions) is nondet.
%
%   beta(o): go_to(X) ends when the agent stands on X; pick(X) once X is carried.
terminates(go_to(X), [agent_at(L), at(X, L)]).
terminates(pick(X), [holding(X)]).

% --- what the environment does by itself ------------------------------------------------------

%!  event(?Event, ?Conditions, ?Deletes, ?Adds) is nondet.
%
%   Walking into the office delivers what the agent carries (agent_at(L) is where the step
%   took it), which no option's operator names.
event(deliver(T), [at(office, L), agent_at(L), holding(T)], [holding(T)], [delivered(T)]).

% --- D-FOCI statements ---------------------------------------------------------------------------

%!  influence(?Statement) is nondet.
%
%   The agent's cell follows from the action and its cell (the walls are fixed); a pick where
%   an item lies takes it; walking into the office with an item delivers it; every step's
%   reward depends on the agent's cell (a decoration costs), a go_to's on reaching its
%   argument's cell and a pick's on holding its item.
influence(any : [action, img:agent_at(X)] +1> img:agent_at(X)).
influence(any : [action, holdable(Y), at(Y, L), img:agent_at(L), holding(Y)] +1> holding(Y)).
influence(any : [at(office, L), img:agent_at(L), holding(coffee)]
                -> (holding(coffee), delivered(coffee))).
influence(any : [at(office, L), img:agent_at(L), holding(mail)]
                -> (holding(mail), delivered(mail))).
influence(any : [img:agent_at(_L)] -> reward).
influence(go_to(X) : [at(X, L), img:agent_at(L)] -> reward).
influence(pick(X) : [holding(X)] -> reward).

% --- literals that are not vector entries ------------------------------------------------------

%!  latent(?Fact) is nondet.
latent(agent_at(_)).

%!  latent_field(?Codec) is nondet.
%
%   How a grounding network reads the latent facts off the image: the agent's cell, as
%   ((row+1)/9, (col+1)/9).
latent_field(cell(L, agent_at(L), 9)).

%!  static(?Literal) is nondet.
%
%   Knowledge about types that no observation carries; the facts are below.
static(holdable(_)).

%!  holdable(?Type) is nondet.
holdable(coffee).
holdable(mail).

% --- observation vector ------------------------------------------------------------------------

%!  default_slots(?Slots) is det.
%
%   One coffee, one mail, one office: the vector does not grow.
default_slots(1).

%!  observation_field(+Slots, -Codec) is multi.
%
%   The coffee, the mail and the office, two entries each: ((row+1)/9, (col+1)/9) on the map,
%   (-1, -1) when carried (never, for the office), (0, 0) when delivered; then one flag per
%   delivered item. The office world has one of each whatever Slots is.
observation_field(_Slots, Codec) :-
    member(Codec, [ cell(L1, at(coffee, L1), holding(coffee), 9),
                    cell(L2, at(mail, L2), holding(mail), 9),
                    cell(L3, at(office, L3), holding(office), 9),
                    flag(delivered(coffee)),
                    flag(delivered(mail))
                  ]).

% --- an example for the prompt -------------------------------------------------------------------

%!  example_state(?Task, ?Facts) is nondet.
example_state(Task, [ agent_at(cell(6, 6)), at(coffee, cell(1, 2)), at(mail, cell(7, 5)),
                      at(office, cell(0, 7)) ]) :-
    task(Task, _).
