:- module(state,
          [ state_from_facts/2,         % +Facts, -State
            holds/3,                    % +Domain, +State, ?Conditions
            state_apply/4,              % +State0, +Deletes, +Adds, -State
            domain_static/2,            % +Domain, +Literal
            goal_problem/3,             % +Domain, +Goal, -Why
            goal_problem/4,             % +Domain, +Goal, +Undefined, -Why
            set_domain_safety/2,        % +Domain, +Safety
            goal_truth/2                % :Goal, -Truth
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

A `{Goal}` only ever runs once it is known to compute and do nothing else (goal_problem/3):
library(sandbox) accepts it, and it neither writes nor reads, nor changes the database,
Prolog's flags or its syntax, loads code, stops the engine or catches the request's time
limit. Loading checks every `{Goal}` a domain file writes (domain.pl) and records them
(set_domain_safety/2); a condition built while planning, which no load saw, is checked when
it is called, and refused with an error. A domain loaded as trusted is not checked.
*/

:- use_module(library(lists)).
:- use_module(library(ordsets)).
:- use_module(library(error)).
:- use_module(library(sandbox)).
:- use_module(source, [message_text/2]).

:- meta_predicate goal_truth(0, -).

:- dynamic domain_safety/2.             % Domain, trusted | checked
:- dynamic checked_condition/3.         % Domain, Name/Arity, Goal: a {Goal} loading checked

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
    safe_condition(D, Goal),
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

%!  goal_truth(:Goal, -Truth:boolean) is det.
%
%   Truth is `true` where Goal has a solution and `false` where it has none: a test, such as
%   "the option's termination condition holds", as the flag a reply carries.
goal_truth(Goal, Truth) :-
    (   call(Goal)
    ->  Truth = true
    ;   Truth = false
    ).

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

%!  set_domain_safety(+Domain:atom, +Safety) is det.
%
%   Records how the `{Goal}` conditions of Domain run from now on: Safety `trusted` (the
%   user vouches for the file: each is called as it is) or `checked(Goals)`, Goals the
%   `{Goal}` terms of the file, each of which passed goal_problem/3 when it loaded: a
%   condition that is an instance of one runs, any other is checked first. A domain with no
%   record is checked at every call.
set_domain_safety(D, Safety) :-
    must_be(atom, D),
    must_be(callable, Safety),
    retractall(domain_safety(D, _)),
    retractall(checked_condition(D, _, _)),
    (   Safety == trusted
    ->  assertz(domain_safety(D, trusted))
    ;   Safety = checked(Goals)
    ->  must_be(list, Goals),
        assertz(domain_safety(D, checked)),
        forall(( member(G, Goals), callable(G) ),
               ( functor(G, Name, Arity),
                 assertz(checked_condition(D, Name/Arity, G)) ))
    ;   domain_error(domain_safety, Safety)
    ).

% A {Goal} condition of D may run: D is trusted, loading checked a goal it is an instance
% of, or goal_problem/3 finds nothing now. Raises a permission error naming the condition.
safe_condition(D, Goal) :-
    (   domain_safety(D, trusted)
    ->  true
    ;   callable(Goal),
        functor(Goal, Name, Arity),
        checked_condition(D, Name/Arity, Checked),
        subsumes_term(Checked, Goal)
    ->  true
    ;   goal_problem(D, Goal, Why)
    ->  throw(error(permission_error(call, domain_condition, {Goal}), context(_, Why)))
    ;   true
    ).

%!  goal_problem(+Domain:atom, +Goal, -Why:string) is semidet.
%
%   Goal, called in Domain (a clause body, a `{Goal}` condition), may do more than compute,
%   and Why says what: library(sandbox)'s safe_goal/1 does not accept it (shell/1, halt/0,
%   file access, an unbound goal, a call to an undefined predicate), or it calls a
%   predicate that writes or reads (format/1,2, writeln/1, print_message/2, read/1),
%   changes the database (assertz/1, retract/1), Prolog's flags or its syntax, loads code
%   (use_module/1), stops the engine (abort/0), a library predicate outside lists, apply,
%   pairs, ordsets, aggregate, occurs, error, assoc, ugraphs, solution_sequences, dif and
%   when, or a predicate of another module; or it catches the request's time limit
%   (`catch(G, _, R)`). Fails for a goal that only computes.
goal_problem(D, Goal, Why) :-
    goal_problem(D, Goal, refuse, Why).

%!  goal_problem(+Domain:atom, +Goal, +Undefined, -Why:string) is semidet.
%
%   As goal_problem/3; Undefined `allow` does not count a call to an undefined predicate as
%   a problem (loading reports those of clause bodies with their line, domain.pl; called,
%   one raises an existence error), `refuse` does. Every goal that Goal calls through
%   control constructs and meta arguments is checked on its own, so an undefined one hides
%   nothing after it from the check.
goal_problem(D, Goal, Undefined, Why) :-
    must_be(atom, D),
    must_be(oneof([allow, refuse]), Undefined),
    once(goal_flaw(D, D, Goal, Undefined, Why)).

% The first line of the message of Error, as SWI-Prolog prints it.
error_line(Error, Line) :-
    message_text(Error, Text),          % bounded: an error term too deep to print says so
    split_string(Text, "\n", " \t", [Line|_]).

% goal_flaw(+Domain, +Module, +Goal, +Undefined, -Why) is nondet: Goal, called in Module by
% the code of Domain, does more than compute (goal_problem/4). A goal with meta arguments
% (meta_predicate/1: 0..9 or ^, control constructs included) is checked as itself, its meta
% arguments stubbed, and each goal it calls on its own; any other goal is checked whole by
% library(sandbox), which walks every predicate it reaches, and then by the built-ins and
% libraries it names. A clause of Domain that Goal calls is checked on its own too.
goal_flaw(_, _, G, _, Why) :-
    var(G),
    !,
    Why = "an unbound goal: what it would call cannot be known".
goal_flaw(D, _, M:G, U, Why) :-
    !,
    (   atom(M)
    ->  goal_flaw(D, M, G, U, Why)
    ;   format(string(Why), "the module of ~q is not an atom", [M:G])
    ).
goal_flaw(_, _, G, _, Why) :-
    \+ callable(G),
    !,
    format(string(Why), "~q is not a goal", [G]).
goal_flaw(D, M, G, U, Why) :-
    (   meta_arguments(M, G, Spec)
    ->  (   stubbed(G, Spec, Stub),
            sandbox_flaw(M, Stub, U, Why)
        ;   meta_goal(M, G, Spec, M1:G1),
            goal_flaw(D, M1, G1, U, Why)
        ;   callee_impurity(D, M, G, Why)
        )
    ;   (   sandbox_flaw(M, G, U, Why)
        ;   callee_impurity(D, M, G, Why)
        )
    ).

sandbox_flaw(M, G, Undefined, Why) :-
    catch(safe_goal(M:G), Error, true),
    nonvar(Error),
    \+ ( Undefined == allow,
         Error = error(existence_error(procedure, _), _) ),
    error_line(Error, Why).

% G has meta arguments that call goals.
meta_arguments(M, G, Spec) :-
    predicate_property(M:G, meta_predicate(Spec)),
    \+ \+ ( arg(_, Spec, S), called_argument(S, _) ).

called_argument(S, S) :-
    integer(S).
called_argument(^, 0).

% Stub is G with every meta argument that calls a goal replaced by a stub that computes
% nothing (stub/0..9): library(sandbox) then checks G's predicate, and its other arguments.
stubbed(G, Spec, Stub) :-
    G =.. [Name|Args],
    Spec =.. [_|Specs],
    maplist(stub_argument, Specs, Args, Stubs),
    Stub =.. [Name|Stubs].

stub_argument(S, A, Stub) :-
    (   called_argument(S, _)
    ->  Stub = state:stub
    ;   Stub = A
    ).

:- public stub/0, stub/1, stub/2, stub/3, stub/4, stub/5, stub/6, stub/7, stub/8, stub/9.

stub.
stub(_).
stub(_, _).
stub(_, _, _).
stub(_, _, _, _).
stub(_, _, _, _, _).
stub(_, _, _, _, _, _).
stub(_, _, _, _, _, _, _).
stub(_, _, _, _, _, _, _, _).
stub(_, _, _, _, _, _, _, _, _).

% A goal that a meta argument of G calls, with the arguments its closure gets added; an
% unbound one stays unbound (goal_flaw/5 names it).
meta_goal(M, G, Spec, M1:G1) :-
    arg(I, Spec, S),
    called_argument(S, Extra),
    arg(I, G, A0),
    strip_module(M:A0, M1, A1),
    (   S == (^)
    ->  existential_goal(A1, A)
    ;   A = A1
    ),
    (   callable(A)
    ->  extended(A, Extra, G1)
    ;   G1 = A
    ).

existential_goal(G0, G) :-
    (   nonvar(G0),
        G0 = _^G1
    ->  existential_goal(G1, G)
    ;   G = G0
    ).

extended(G, 0, G) :- !.
extended(G0, N, G) :-
    G0 =.. L0,
    length(Extra, N),
    append(L0, Extra, L),
    G =.. L.

callee_impurity(D, M, G, Why) :-
    functor(G, Name, Arity),
    (   predicate_property(M:G, imported_from(IM))
    ->  true
    ;   predicate_property(M:G, implementation_module(IM))
    ->  true
    ;   IM = M
    ),
    (   IM == D
    ->  fail                            % the domain's own: its clauses are checked
    ;   module_property(IM, class(system))
    ->  builtin_impurity(G, Name/Arity, Why)
    ;   module_property(IM, class(library)),
        pure_library(IM)
    ->  fail
    ;   module_property(IM, class(library))
    ->  pure_libraries(Libraries),
        atomic_list_concat(Libraries, ', ', Listed),
        format(string(Why), "it calls ~q of library module ~q; a domain file may call its \c
               own predicates, the built-ins and the libraries ~w", [Name/Arity, IM, Listed])
    ;   \+ predicate_property(M:G, defined)
    ->  fail                            % undefined: loading reports it
    ;   format(string(Why), "it calls ~q of module ~q; a domain file calls its own \c
               predicates, the built-ins and a few libraries only", [Name/Arity, IM])
    ).

builtin_impurity(G, PI, Why) :-
    (   impure_builtin(PI, What)
    ->  true
    ;   memory_output(PI, I),
        arg(I, G, Output),
        \+ ( nonvar(Output), memory_sink(Output) )
    ->  What = "writes output"
    ;   catcher(PI),
        arg(2, G, Catcher),
        \+ Catcher \= time_limit_exceeded
    ->  What = "catches time_limit_exceeded, the time limit of every request"
    ),
    format(string(Why), "it calls ~q, which ~w", [PI, What]).

% The built-ins that library(sandbox) accepts but that do more than compute.
impure_builtin(PI, What) :-
    impure_builtins(What, PIs),
    memberchk(PI, PIs),
    !.

impure_builtins("writes output",
                [ format/1, format/2, writeln/1, write/1, print/1, writeq/1,
                  write_canonical/1, write_term/2, nl/0, tab/1, put_char/1, put_code/1,
                  put_byte/1, print_message/2, print_message_lines/3, portray_clause/1,
                  listing/0, listing/1, flush_output/0, ttyflush/0 ]).
impure_builtins("reads input",
                [ read/1, read_term/2, read_clause/1, get_char/1, get_code/1, get_byte/1,
                  peek_char/1, peek_code/1, peek_byte/1, skip/1, get0/1, get/1 ]).
impure_builtins("changes the database",
                [ assert/1, asserta/1, assertz/1, asserta/2, assertz/2, retract/1,
                  retractall/1, abolish/1, abolish/2, erase/1, recorda/2, recorda/3,
                  recordz/2, recordz/3, flag/3, nb_setval/2, b_setval/2, nb_linkval/2,
                  abolish_all_tables/0 ]).
impure_builtins("loads code",
                [ use_module/1, use_module/2, ensure_loaded/1, consult/1, load_files/1,
                  load_files/2, reexport/1, reexport/2, autoload/1, autoload/2 ]).
impure_builtins("changes Prolog's flags or its syntax",
                [ set_prolog_flag/2, create_prolog_flag/3, op/3, style_check/1,
                  set_prolog_stack/2, set_stream/2 ]).
impure_builtins("stops the engine", [abort/0, halt/0, halt/1]).

% Output goes to the argument I of these, harmless only into a term (atom(A), string(S)).
memory_output(format/3, 1).
memory_output(with_output_to/2, 1).

memory_sink(atom(_)).
memory_sink(string(_)).
memory_sink(codes(_)).
memory_sink(codes(_, _)).
memory_sink(chars(_)).
memory_sink(chars(_, _)).

catcher(catch/3).
catcher(catch_with_backtrace/3).

pure_library(Module) :-
    pure_libraries(Modules),
    memberchk(Module, Modules).

pure_libraries([ lists, apply, pairs, ordsets, aggregate, occurs, error, assoc, ugraphs,
                 solution_sequences, dif, when ]).
