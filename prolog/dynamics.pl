:- module(dynamics,
          [ moved_fact/2,               % +Domain, +Fact
            step_explanation/4,         % +Domain, +Before, +After, -Explanation
            option_effects_unmet/5      % +Domain, +Start, +Facts, +Option, -Unmet
          ]).

/** <module> Does the knowledge explain what the environment did?

A domain file is a model of its world: its operators (operator/4) say what each option
changes, and the planner plans on them. This module compares that model with what an
environment's step did to the facts (`info["facts"]` before and after it), so that an
environment whose dynamics the knowledge does not predict (a pour that also waters a second
plant) is named instead of trained on. A step's change is *explained* when, in order:

  1. **Moved facts are set aside.** A latent fact that primitive actions move under every
     option, which the domain file says with a D-FOCI statement `any : [action, ...] +1>
     img:F` (the agent's cell), may change at every step. The conditions below are read in
     the state *between*: the facts before the step, with the moved facts as they are after
     it (the agent has walked onto the office cell when the office takes the coffee), or,
     where the step used up a moved fact (a latent full can that a pour empties), in the
     state before.
  2. **Events take what the environment does by itself.** `event(Name, Conditions, Deletes,
     Adds)` (optional, STRIPS-shaped like operator/4) is a change the environment makes that
     no option's operator names: walking into the office with the coffee delivers it. Every
     event whose conditions hold (as 1. says) may fire, several at a step.
  3. **One operator takes the rest.** What is left must be covered by the effects of one
     operator grounding whose conditions hold (as 1. says): each fact that became
     true an instance of one of its adds, each fact that became false of one of its deletes.
     A primitive step realises at most one option's effects, so pick(p1) and pick(p2) both
     applicable never explain two passengers boarding at once.

Partial effects are explained (an operator's effects may land over several steps); that an
option's effects are all there once its beta(o) holds is option_effects_unmet/5's check.
*/

:- use_module(library(lists)).
:- use_module(library(apply)).
:- use_module(library(ordsets)).
:- use_module(state).
:- use_module(dfoci, [dfoci_statement/6]).

%!  moved_fact(+Domain:atom, +Fact) is semidet.
%
%   Primitive actions may change the latent Fact at any step: a D-FOCI statement of Domain
%   for every option, with the action among its influents, has `img:F` as its next-step
%   resultant and Fact is an instance of F.
moved_fact(D, Fact) :-
    dfoci_statement(D, _, Option, Influents, Resultants, Timing),
    Option == any,
    Timing == next,
    memberchk(action, Influents),
    member(img:F, Resultants),
    subsumes_term(F, Fact),
    !.

%!  step_explanation(+Domain:atom, +Before:list, +After:list, -Explanation) is det.
%
%   Explanation says whether the knowledge of Domain explains the change from the ground
%   facts Before to After (the rule is this module's header):
%
%     - `explained(Operator, Events)`: Operator the grounding that covers the change (`none`
%       where events or moved facts alone do), Events the events that fired;
%     - `unexplained(Changes, Best)`: Changes the changed facts nothing covers, each
%       `change(Fact, Sign, Others, Blocked)` (Sign `added` or `deleted`; Others the
%       applicable groundings that would cover it alone; Blocked `blocked(Name, Condition)`
%       for each operator or event that names it but does not apply, with its first
%       condition that fails); Best `best(Op, Deletes, Adds)`, the applicable grounding that covers most of
%       the change, or `none`.
step_explanation(D, Before, After, Explanation) :-
    state_from_facts(Before, S0),
    state_from_facts(After, S1),
    partition(moved_fact(D), S0, _, Kept0),
    partition(moved_fact(D), S1, Moved1, _),
    ord_union(Kept0, Moved1, Between),
    exclude(moved_fact(D), S1, Kept1),
    ord_subtract(Kept1, Kept0, Added),
    ord_subtract(Kept0, Kept1, Deleted),
    findall(added(F), member(F, Added), As),
    findall(deleted(F), member(F, Deleted), Ds),
    append(As, Ds, Changes),
    Where = states(S0, Between),
    fired_events(D, Where, Events),
    exclude(covered_by_any(Events), Changes, Left),
    explanation(D, Where, Left, Events, Explanation).

explanation(_, _, [], Events, explained(none, Names)) :-
    !,
    event_names(Events, Names).
explanation(D, Where, Left, Events, Explanation) :-
    applicable_effects(D, Where, Groundings),
    (   member(G, Groundings),
        maplist(covered_by(G), Left)
    ->  G = effects(Op, _, _),
        event_names(Events, Names),
        Explanation = explained(Op, Names)
    ;   best_grounding(Groundings, Left, Best),
        uncovered(Best, Left, Unexplained),
        maplist(change_detail(D, Where, Groundings), Unexplained, Details),
        best_term(Best, BestTerm),
        Explanation = unexplained(Details, BestTerm)
    ).

% Conditions hold in the state between or, where a moved fact is one the step used up (a
% latent full can that a pour empties), in the state before.
holds_at(D, states(Before, Between), Conditions) :-
    (   holds(D, Between, Conditions)
    ;   holds(D, Before, Conditions)
    ).

% Events are effects(Name, Deletes, Adds) of each event whose conditions hold at Where.
fired_events(D, Where, Events) :-
    (   current_predicate(D:event/4)
    ->  findall(effects(E, Ds, As), (D:event(E, C, Ds, As), holds_at(D, Where, C)), Events0),
        list_to_set(Events0, Events)
    ;   Events = []
    ).

event_names(Events, Names) :-
    findall(E, member(effects(E, _, _), Events), Names0),
    list_to_set(Names0, Names).

% The effects of every operator grounding whose conditions hold at Where, in file order.
applicable_effects(D, Where, Groundings) :-
    findall(effects(Op, Ds, As), (D:operator(Op, C, Ds, As), holds_at(D, Where, C)), G0),
    list_to_set(G0, Groundings).

covered_by_any(Effects, Change) :-
    member(G, Effects),
    covered_by(G, Change),
    !.

covered_by(effects(_, _, Adds), added(F)) :-
    member(A, Adds),
    subsumes_term(A, F),
    !.
covered_by(effects(_, Deletes, _), deleted(F)) :-
    member(X, Deletes),
    subsumes_term(X, F),
    !.

% The grounding that covers most of Left (the first of those that tie); none if none covers
% any of it.
best_grounding(Groundings, Left, Best) :-
    findall(N-G, ( member(G, Groundings),
                   include(covered_by(G), Left, Covered),
                   length(Covered, N),
                   N > 0
                 ), Scored),
    (   Scored == []
    ->  Best = none
    ;   foldl(better, Scored, 0-none, _-Best)
    ).

better(N-G, N0-G0, Best) :-
    (   N > N0
    ->  Best = N-G
    ;   Best = N0-G0
    ).

uncovered(none, Left, Left) :-
    !.
uncovered(G, Left, Unexplained) :-
    exclude(covered_by(G), Left, Unexplained).

best_term(none, none).
best_term(effects(Op, Ds, As), best(Op, Ds, As)).

change_detail(D, Where, Groundings, Change, change(F, Sign, Others, Blocked)) :-
    Change =.. [Sign, F],
    findall(Op, (member(G, Groundings), covered_by(G, Change), G = effects(Op, _, _)), Others),
    findall(blocked(Name, Why), blocked_effect(D, Where, Change, Name, Why), Blocked0),
    list_to_set(Blocked0, Blocked).

% An operator or event with an effect that is Change's fact, whose conditions do not hold at
% Where: Why is its first condition that fails in the state between, with the bindings the
% effect and the conditions before it gave (pick(mail), its agent_at(cell(6,0))).
blocked_effect(D, states(S0, S), Change, Name, Why) :-
    (   D:operator(Name, Conditions, Deletes, Adds)
    ;   current_predicate(D:event/4),
        D:event(Name, Conditions, Deletes, Adds)
    ),
    effect_of(Change, Deletes, Adds),
    \+ holds_at(D, states(S0, S), Conditions),
    first_failing(D, S, Conditions, Why).

effect_of(added(F), _, Adds) :-
    member(F, Adds).
effect_of(deleted(F), Deletes, _) :-
    member(F, Deletes).

first_failing(D, S, [C|Cs], Why) :-
    (   holds(D, S, [C])
    ->  once(holds(D, S, [C])),
        first_failing(D, S, Cs, Why)
    ;   Why = C
    ).

%!  option_effects_unmet(+Domain:atom, +Start:list, +Facts:list, +Option, -Unmet:list) is det.
%
%   Unmet are the effects of Option that do not hold over Facts, its beta(o) holding there:
%   `add(F)` for an add that is not a fact, `delete(F)` for a delete that still is (one no
%   add re-makes, as agent_at(_) and agent_at(L) of a move). The operator is bound by its
%   conditions over Start, the facts where the option began, or over Facts: where they bind
%   it in several ways (go_to(wood) with two woods, or a wood the walk made on its way), one
%   binding whose effects all hold is enough, and Unmet is the first binding's otherwise.
%   [] when the conditions hold over neither (the planner's state was not the world's:
%   nothing to compare).
option_effects_unmet(D, Start, Facts, Option, Unmet) :-
    state_from_facts(Start, S0),
    state_from_facts(Facts, S),
    findall(U, ( member(Where, [S0, S]),
                 D:operator(Option, Conditions, Deletes, Adds),
                 holds(D, Where, Conditions),
                 unmet_effects(D, S, Deletes, Adds, U)
               ), Bindings),
    (   ( Bindings == [] ; memberchk([], Bindings) )
    ->  Unmet = []
    ;   Bindings = [Unmet|_]
    ).

unmet_effects(D, S, Deletes, Adds, Unmet) :-
    findall(add(A), (member(A, Adds), \+ holds(D, S, [A])), Missing),
    findall(delete(X), ( member(X, Deletes),
                         \+ (member(A, Adds), \+ X \= A),
                         holds(D, S, [X])
                       ), Kept),
    append(Missing, Kept, Unmet).
