:- module(dfoci,
          [ dfoci_statement/6,          % +Domain, ?Id, ?Option, ?Influents, ?Resultants, ?Timing
            option_closure/4,           % +Domain, +Option, -Literals, -Fired
            option_relevant_literals/3, % +Domain, +Option, -Literals
            lifted_option_closure/4,    % +Domain, +Name/Arity, -Option, -Literals
            statement_closure/4,        % +Domain, +Id, +Option, -Literals
            statement_applies/2,        % ?StatementOption, +Option
            statement_parts/5,          % +Statement, -Option, -Influents, -Resultants, -Timing
            role_marker/1,              % ?Marker
            mentions_role/1             % +Term
          ]).

/** <module> D-FOCI statements and the relevant-literal closure of an option

A domain file writes its dynamic first-order conditional influence statements (paper eq. 1)
as facts of influence/1, in a syntax that reads like the paper:

    influence(pick(P) : [action, in_taxi(P), at(P, _Y), img:taxi_at(_X)] +1> in_taxi(P)).
    influence(pick(P) : [in_taxi(P)] -> reward).
    influence(any : [action, img:taxi_at(X)] +1> img:taxi_at(X)).

`Option : Influents +1> Resultant` is a next-step influence and `Option : Influents ->
Resultant` a same-step one; both parse with the standard operators (`+ 1 >` is `+`, then `>`),
so a domain file needs no operator declarations. Option `any` applies to every option.
Latent literals, grounded only by an image, are written `img:Literal`; `action` may be an
influent and `reward` a resultant. A statement with several resultants writes them as a
conjunction `(A, B)` or a list `[A, B]`.

The closure of an option (paper Sec. III-B) starts at `reward` and collects the influents of
every applicable statement whose resultant unifies with a collected literal, until nothing
new appears. Each use of a statement renames its variables apart; the option's arguments stay
bound, so drop(p1) never pulls in p2. Literals are templates: an unbound argument stands for
any value, and two templates that are variants count once.

Static facts narrow a statement (typed closures). An influent that the domain declares
static with static/1 (`holdable(Y)`: knowledge about types, the same in every state) is
evaluated against the domain's facts when the statement is used, and each solution gives
one narrowed grounding of the statement; the closure is the union of the narrowed
groundings. So Craftworld's

    influence(any : [holdable(Y), holding(Y), at(Y, _L)] +1> holding(Y)).

contributes holding(axe), at(axe, _), holding(hammer), ... for each holdable type, never
at(_, _), which would select every object. A statement whose static influent has no
solution contributes nothing. A static influent that holds an option argument of a lifted
closure (a role marker, see lifted_option_closure/4) is not evaluated: the argument is
unknown until the option is grounded, so the template is kept as written.
*/

:- use_module(library(lists)).
:- use_module(library(apply)).
:- use_module(library(error)).
:- use_module(library(pairs)).
:- use_module(library(occurs)).
:- use_module(state, [domain_static/2]).

%!  dfoci_statement(+Domain:atom, ?Id:integer, ?Option, ?Influents:list,
%!                  ?Resultants:list, ?Timing:atom) is nondet.
%
%   The Id-th influence statement of Domain (1-based, in file order) says that, during
%   Option (`any` for every option), Influents influence each of Resultants at the same step
%   (Timing `same`) or at the next step (Timing `next`). Raises a domain error naming a
%   statement that fits neither form or has an unbound resultant (which would match every
%   literal); loading reports both with their line (lint:domain_problem/2).
dfoci_statement(D, Id, Option, Influents, Resultants, Timing) :-
    findall(S, D:influence(S), Statements),
    nth1(Id, Statements, S),
    (   statement_parts(S, Option, Influents, Resultants, Timing),
        maplist(nonvar, Resultants)
    ->  true
    ;   domain_error(dfoci_statement, S)
    ).

%!  statement_parts(+Statement, -Option, -Influents:list, -Resultants:list,
%!                  -Timing:atom) is semidet.
%
%   Statement is `Option : Influents +1> Resultant` (Timing `next`) or `Option : Influents ->
%   Resultant` (Timing `same`), Influents a list; Resultants is its resultant as a list (a
%   conjunction or a list of several; an unbound resultant gives [_], for the caller to
%   reject). Fails on anything else. The one parser of statements: the closure and the load
%   checks both use it.
statement_parts(S, _, _, _, _) :-
    var(S),
    !,
    fail.
statement_parts((Option : (Influents + 1)) > Resultant, Option, Influents, Rs, next) :-
    !,
    is_list(Influents),
    resultant_list(Resultant, Rs).
statement_parts((Option : Influents) -> Resultant, Option, Influents, Rs, same) :-
    is_list(Influents),
    resultant_list(Resultant, Rs).

resultant_list(R, [R]) :-
    var(R),
    !.
resultant_list(Rs, Rs) :-
    is_list(Rs),
    !.
resultant_list((A, B), [A|Rs]) :-
    !,
    resultant_list(B, Rs).
resultant_list(R, [R]).

%!  option_relevant_literals(+Domain:atom, +Option, -Literals:list) is det.
%
%   Literals are the relevant literal templates of Option: the closure from `reward` over
%   the applicable statements, in a canonical order, `reward` itself left out.
%
%       ?- option_relevant_literals(taxi, pick(p1), Ls).
%       Ls = [action, at(p1, _), img:taxi_at(_), in_taxi(p1)].
option_relevant_literals(D, Option, Literals) :-
    option_closure(D, Option, Literals, _).

%!  option_closure(+Domain:atom, +Option, -Literals:list, -Fired:list(integer)) is det.
%
%   As option_relevant_literals/3; Fired lists the ids of the statements that contributed,
%   in increasing order (see dfoci_statement/6).
option_closure(D, Option, Literals, Fired) :-
    must_be(callable, Option),
    findall(stmt(Id, O, I, R), dfoci_statement(D, Id, O, I, R, _), Statements),
    closure_([reward], D-Statements, Option, [reward], Seen, [], Fired0),
    exclude(==(reward), Seen, Literals0),
    canonical_order(Literals0, Literals),
    sort(Fired0, Fired).

%!  lifted_option_closure(+Domain:atom, +Name/Arity, -Option, -Literals:list) is det.
%
%   The closure of the lifted option Name/Arity: Option is `Name('$role'(1), ...)`, and every
%   argument of the option in Literals appears as its role marker. This is the closure any
%   grounding shares, so one network can serve drop(p1) and drop(p3) alike.
lifted_option_closure(D, Name/Arity, Option, Literals) :-
    must_be(atom, Name),
    must_be(nonneg, Arity),
    numlist_(Arity, Roles),
    maplist(role_marker_, Roles, Markers),
    Option =.. [Name|Markers],
    option_relevant_literals(D, Option, Literals).

%!  statement_closure(+Domain:atom, +Id:integer, +Option, -Literals:list) is det.
%
%   Literals are what the Id-th statement (dfoci_statement/6) brings into the closure of
%   Option: its influents, in every narrowed grounding of it whose resultant the closure of
%   Option collects, and every literal the closure collects from them in turn; canonical
%   order, `reward` left out. [] where the statement does not fire for Option.
%
%       ?- statement_closure(taxi, 4, drop(p1), Ls).
%       Ls = [action, at(p1, _), at_dest(p1), dest(p1, _), img:taxi_at(_), in_taxi(p1)].
statement_closure(D, Id, Option, Literals) :-
    must_be(positive_integer, Id),
    must_be(callable, Option),
    findall(stmt(I, O, In, R), dfoci_statement(D, I, O, In, R, _), Statements),
    closure_([reward], D-Statements, Option, [reward], Collected, [], _),
    findall(Influents,
            ( member(L, Collected),
              influencing(L, D-Statements, Option, Id, Influents)
            ),
            Found),
    foldl(add_templates, Found, [reward]-[], Seen0-Queue0),
    closure_(Queue0, D-Statements, Option, Seen0, Seen, [], _),
    exclude(==(reward), Seen, Literals0),
    canonical_order(Literals0, Literals).

add_templates(Influents, Seen0-Queue0, Seen-Queue) :-
    foldl(add_template, Influents, Seen0-Queue0, Seen-Queue).

%!  role_marker(?Marker) is semidet.
%
%   Marker stands for an option argument in a lifted closure.
role_marker('$role'(I)) :-
    integer(I).

role_marker_(I, '$role'(I)).

%!  mentions_role(+Term) is semidet.
%
%   Term (an option, a literal template) holds a role marker: it is lifted.
mentions_role(Term) :-
    sub_term(M, Term),
    nonvar(M),
    role_marker(M),
    !.

numlist_(0, []) :- !.
numlist_(N, L) :- numlist(1, N, L).

closure_([], _, _, Seen, Seen, Fired, Fired).
closure_([L|Queue0], Statements, Option, Seen0, Seen, Fired0, Fired) :-
    findall(Id-Influents,
            influencing(L, Statements, Option, Id, Influents),
            Found),
    foldl(collect, Found, Seen0-Queue0-Fired0, Seen1-Queue1-Fired1),
    closure_(Queue1, Statements, Option, Seen1, Seen, Fired1, Fired).

% influencing(+L, +D-Statements, +Option, -Id, -Influents): a statement applicable to Option,
% renamed apart, has a resultant that unifies with (a copy of) the template L; one solution
% per narrowed grounding (narrowed/2).
influencing(L, D-Statements, Option, Id, Influents) :-
    member(stmt(Id, O0, I0, R0), Statements),
    copy_term(O0-I0-R0, O-Influents-Resultants),
    statement_applies(O, Option),
    copy_term(L, L1),
    member(L1, Resultants),
    narrowed(D, Influents).

% narrowed(+Domain, ?Influents) is nondet: every static influent that holds no role marker
% is true in Domain, its solutions binding the statement's variables.
narrowed(D, Influents) :-
    include(evaluated_static(D), Influents, Statics),
    maplist(static_fact(D), Statics).

evaluated_static(D, L) :-
    domain_static(D, L),
    \+ mentions_role(L).

static_fact(D, L) :-
    call(D:L).

%!  statement_applies(?StatementOption, +Option) is semidet.
%
%   A statement written for StatementOption (`any`, or an option pattern such as `go_to(P)`)
%   applies while Option runs; a pattern's variables are bound to a copy of Option's
%   arguments.
statement_applies(any, _) :- !.
statement_applies(O, Option) :-
    copy_term(Option, O).

collect(Id-Influents, Seen0-Queue0-Fired0, Seen-Queue-[Id|Fired0]) :-
    foldl(add_template, Influents, Seen0-Queue0, Seen-Queue).

add_template(T, Seen0-Queue0, Seen-Queue) :-
    (   member(S, Seen0), S =@= T
    ->  Seen = Seen0, Queue = Queue0
    ;   append(Seen0, [T], Seen),
        append(Queue0, [T], Queue)
    ).

% Alphabetical order of the written templates: stable, unlike the order of variables.
canonical_order(Templates, Sorted) :-
    map_list_to_pairs(template_key, Templates, Pairs),
    keysort(Pairs, SortedPairs),
    pairs_values(SortedPairs, Sorted).

template_key(T, Key) :-
    copy_term(T, T1),
    numbervars(T1, 0, _),
    format(string(Key), "~W", [T1, [quoted(true), numbervars(true)]]).
