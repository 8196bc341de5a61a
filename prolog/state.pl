:- module(state,
          [ state_from_facts/2,         % +Facts, -State
            holds/3,                    % +Domain, +State, ?Conditions
            state_apply/4,              % +State0, +Deletes, +Adds, -State
            domain_static/2             % +Domain, +Literal
          ]).

/** <module> States of ground facts and the condition language over them

A state is an ordered set of ground facts, passed explicitly: nothing here asserts or
retracts. Methods, operators, option terminations and derived literals of a domain file all
state their conditions in one small language, a list of

  - `Fact`     a fact of the state (it unifies with one, binding variables), a static fact of
               the domain (declared with static/1, e.g. `holdable(axe)`), or a derived literal
               (declared with derived/2, whose body is again a condition list);
  - `\+ C`     C, a condition, a list or a conjunction `(A, B)` of them, has no solution;
  - `{Goal}`   a plain Prolog goal, called in the domain module (`{X \== Y}`).
*/

:- use_module(library(lists)).
:- use_module(library(ordsets)).
:- use_module(library(error)).

%!  state_from_facts(+Facts:list, -State:list) is det.
%
%   State is the ordered set of the ground facts Facts. Raises a type error if a fact is not
%   ground, because a state with variables in it would make every condition test unsound.
state_from_facts(Facts, State) :-
    must_be(list, Facts),
    (   member(F, Facts), \+ ground(F)
    ->  type_error(ground_fact, F)
    ;   sort(Facts, State)
    ).

%!  holds(+Domain:atom, +State:list, ?Conditions:list) is nondet.
%
%   Conditions all hold in State, read with the static and derived knowledge of Domain.
%   Solutions bind the variables of Conditions.
holds(_, _, []).
holds(D, S, [C|Cs]) :-
    holds_one(D, S, C),
    holds(D, S, Cs).

holds_one(D, S, \+ C) :-
    !,
    \+ holds_one(D, S, C).
holds_one(D, _, {Goal}) :-
    !,
    call(D:Goal).
holds_one(D, S, Cs) :-
    is_list(Cs),
    !,
    holds(D, S, Cs).
holds_one(D, S, (A, B)) :-
    !,
    holds_one(D, S, A),
    holds_one(D, S, B).
holds_one(D, S, L) :-
    domain_derived(D, L),
    !,
    D:derived(L, Body),
    holds(D, S, Body).
holds_one(D, _, L) :-
    domain_static(D, L),
    !,
    call(D:L).
holds_one(_, S, L) :-
    member(L, S).

domain_derived(D, L) :-
    current_predicate(D:derived/2),
    \+ \+ D:derived(L, _).

%!  domain_static(+Domain:atom, +Literal) is semidet.
%
%   Literal is of a kind that Domain declares static with static/1: knowledge about types,
%   true or false in every state, that no observation carries (`holdable(axe)`).
domain_static(D, L) :-
    current_predicate(D:static/1),
    \+ \+ D:static(L).

%!  state_apply(+State0:list, +Deletes:list, +Adds:list, -State:list) is det.
%
%   State is State0 without every fact that unifies with a template of Deletes, plus the
%   facts of Adds (STRIPS effects). Adds must be ground.
state_apply(S0, Deletes, Adds, S) :-
    exclude(deleted_by(Deletes), S0, S1),
    state_from_facts(Adds, AddSet),
    ord_union(S1, AddSet, S).

deleted_by(Deletes, Fact) :-
    member(D, Deletes),
    \+ Fact \= D,
    !.
