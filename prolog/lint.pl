:- module(lint,
          [ domain_problem/2            % +Domain, -Problem
          ]).

/** <module> Checking that a loaded domain is consistent

Once a domain file has loaded safely (domain.pl), its knowledge is checked for what would
otherwise fail silently later: a domain predicate the file does not define, a call to an
undefined predicate, a condition on a fact the domain does not know, an `img:` literal
nobody declared latent, an operator without a termination condition, a method that names
neither an option nor a task, or one that would make the planner recurse forever. Those
are errors; a warning is something that loads and is used but does not do what it seems to
(a D-FOCI statement for one grounding of a lifted option, whose literals that option's
network never sees). Messages write a clause's variables with the names the file gave them
(source.pl).
*/

:- use_module(library(lists)).
:- use_module(library(apply)).
:- use_module(library(error)).
:- use_module(library(prolog_codewalk)).
:- use_module(library(occurs)).
:- use_module(source, [named_problems/2, message_of/3, message_text/2]).
:- use_module(htn, [primitive_task/2, domain_operator/2]).
:- use_module(dfoci).
:- use_module(observation).

%!  domain_problem(+Domain:atom, -Problem) is nondet.
%
%   Problem is `problem(Kind, File, Line, Message)` for an inconsistency in Domain, Kind
%   `error`, or `warning` for a clause that loads and is used but does not do what it seems
%   to: a D-FOCI statement written for some groundings of a lifted option only, which brings
%   literals into their closures that the option's network (one for every grounding, its
%   input from the lifted closure) never sees. A clean domain has neither.
domain_problem(D, Problem) :-
    must_be(atom, D),
    module_property(D, file(File)),
    findall(P, missing_predicate(D, File, P), Missing),
    findall(P, undefined_problem(D, P), Undefined),
    (   Missing \== []
    ->  member(Problem, Missing)
    ;   Undefined \== []
    ->  member(Problem, Undefined)
    ;   % found first, then named in one reading of the file (source:named_problems/2)
        findall(F, catch(clause_found(D, F), E, F = caught(E)), Found0),
        maplist(caught_problem(File), Found0, Found),
        named_problems(Found, Problems),
        member(Problem, Problems)
    ).

% An error raised while checking the clauses ends the check, as one problem; the bridge's
% time limit on the whole request is raised on.
caught_problem(File, Found0, Found) :-
    (   Found0 = caught(E)
    ->  (   E == time_limit_exceeded
        ->  throw(E)
        ;   anonymous(E, E1),           % no clause to name its variables
            message_text(E1, Msg),
            Found = problem(error, File, 0, Msg)
        )
    ;   Found = Found0
    ).

% A copy of Term with every variable written `_`.
anonymous(Term, Copy) :-
    copy_term(Term, Copy),
    term_variables(Copy, Vars),
    maplist(=('$VAR'('_')), Vars).

missing_predicate(D, File, problem(error, File, 0, Msg)) :-
    required(PI),
    \+ current_predicate(D:PI),
    format(string(Msg), "domain ~q does not define ~q", [D, PI]).

required(task/2).
required(method/4).
required(operator/4).
required(terminates/2).
required(influence/1).
required(observation_field/2).
required(default_slots/1).
required(latent/1).

% A problem of a clause of D, as source:named_problems/2 takes it.
clause_found(D, found(Kind, File, Line, Clause, Msg)) :-
    (   clause_problem(D, Ref, Clause, Msg),
        Kind = error
    ;   clause_warning(D, Ref, Clause, Msg),
        Kind = warning
    ),
    clause_location(Ref, File, Line).

undefined_problem(D, problem(error, File, Line, Msg)) :-
    undefined_call(D, Callee, Ref),
    clause_location(Ref, File, Line),
    strip_module(Callee, _, Goal),
    functor(Goal, Name, Arity),
    format(string(Msg), "call to undefined predicate ~q", [Name/Arity]).

clause_location(Ref, File, Line) :-
    (   clause_property(Ref, file(File)),
        clause_property(Ref, line_count(Line))
    ->  true
    ;   File = '', Line = 0
    ).

% clause_problem(+Domain, -Ref, -Clause, -Message): an error in the clause Ref of Domain,
% Clause (as clause/3 gives it); Message is Format-Args (message_of/3) or a string.
clause_problem(D, Ref, influence(S), Msg) :-
    clause(D:influence(S), true, Ref),
    statement_problem(D, S, Msg).
clause_problem(D, Ref, operator(Op, Conds, Deletes, Adds), Msg) :-
    clause(D:operator(Op, Conds, Deletes, Adds), true, Ref),
    (   condition_problem(D, Conds, Msg)
    ;   \+ clause(D:terminates(Op, _), _),
        message_of(Msg, "option ~q has no terminates/2 clause (its termination condition)", [Op])
    ).
clause_problem(D, Ref, method(Task, Name, Conds, Subtasks), Msg) :-
    clause(D:method(Task, Name, Conds, Subtasks), true, Ref),
    condition_problem(D, Conds, Msg).
clause_problem(D, Ref, method(Task, Name, Conds, Subtasks), Msg) :-
    clause(D:method(Task, Name, Conds, Subtasks), true, Ref),
    (   \+ is_list(Subtasks)
    ->  message_of(Msg, "method ~q of ~q: subtasks must be a list, not ~q", [Name, Task, Subtasks])
    ;   member(S, Subtasks),
        \+ primitive_task(D, S),
        \+ compound_task(D, S)
    ->  message_of(Msg, "method ~q of ~q names ~q, which is neither an option (operator/4) \c
               nor a task with a method", [Name, Task, S])
    ;   Subtasks = [First|_],
        left_reaches(D, First, Task, [])
    ->  message_of(Msg, "method ~q of ~q can expand into ~q again before any option runs: \c
               the planner would recurse forever", [Name, Task, Task])
    ).
clause_problem(D, Ref, task(Task, Description), Msg) :-
    clause(D:task(Task, Description), true, Ref),
    \+ compound_task(D, Task),
    message_of(Msg, "task ~q has no method (method/4)", [Task]).
clause_problem(D, Ref, terminates(Op, Conds), Msg) :-
    clause(D:terminates(Op, Conds), true, Ref),
    (   condition_problem(D, Conds, Msg)
    ;   \+ primitive_task(D, Op),
        message_of(Msg, "terminates/2 names ~q, which is not an option (no operator/4)", [Op])
    ).
clause_problem(D, Ref, latent_field(Codec), Msg) :-
    current_predicate(D:latent_field/1),
    clause(D:latent_field(Codec), true, Ref),
    latent_field_problem(D, Codec, Msg).
clause_problem(D, Ref, _, Msg) :-
    once(clause(D:observation_field(_, _), _, Ref)),
    domain_slots(D, Slots),
    domain_operator(D, Name/Arity),
    unequal_groundings(D, Slots, Name/Arity, G1-N1, G2-N2),
    message_of(Msg, "observation_field/2 gives ~q ~d input entries and ~q ~d (with ~d \c
           slots): one network serves every grounding of ~q, so each needs as many",
           [G1, N1, G2, N2, Slots, Name/Arity]).
clause_problem(D, Ref, default_slots(Slots), Msg) :-
    clause(D:default_slots(Slots), _, Ref),
    \+ ( catch(once(D:default_slots(S)), _, fail),
         integer(S), S > 0
       ),
    nth_clause(D:default_slots(_), 1, Ref),
    message_of(Msg, "default_slots(~q): the number of object slots must be a positive \c
               integer", [Slots]).
clause_problem(D, Ref, event(Event, Conds, Deletes, Adds), Msg) :-
    current_predicate(D:event/4),
    clause(D:event(Event, Conds, Deletes, Adds), true, Ref),
    (   condition_problem(D, Conds, Msg)
    ;   primitive_task(D, Event),
        message_of(Msg, "event ~q has the name of an option (operator/4): an event is what \c
                   the environment does by itself, an option what the agent does", [Event])
    ).
clause_problem(D, Ref, derived(Head, Body), Msg) :-
    current_predicate(D:derived/2),
    clause(D:derived(Head, Body), true, Ref),
    condition_problem(D, Body, Msg).

% clause_warning(+Domain, -Ref, -Clause, -Message): a clause of Domain that loads and is used
% but does not do what it seems to. A statement written for some groundings of a lifted
% option only (`go_to(door) : [at(door, L), img:agent_at(L)] -> reward`) fires in their
% closures, but one network serves every grounding and its input comes from the lifted
% closure (observation.pl): the literals the statement brings in reach no network. Named
% for the groundings the statement's option names, or, written with variables
% (`move(X, X)`), for those the layout can tell (layout_grounding/4).
clause_warning(D, Ref, influence(S), Msg) :-
    clause(D:influence(S), true, Ref),
    parts(S, Option, Influents, Resultants),
    callable(Option),
    Option \== any,
    \+ every_grounding(Option),
    primitive_task(D, Option),
    maplist(nonvar, Resultants),        % else an error (statement_problem/3)
    nth_clause(D:influence(_), Id, Ref),
    dfoci_statement(D, Id, O, I, R, _),
    O-I-R =@= Option-Influents-Resultants,
    functor(Option, Name, Arity),
    domain_slots(D, Slots),
    findall(Text, statement_unseen(D, Slots, Id, Option, Name/Arity, Text), Texts0),
    list_to_set(Texts0, Texts),
    Texts \== [],
    atomic_list_concat(Texts, ', ', Unseen),
    message_of(Msg, "statement for ~q, some groundings of ~q only: one network serves every \c
               grounding, its input from the lifted closure, so the network of ~q will not \c
               see ~w (write the statement for every grounding of ~q to give it these inputs)",
               [Option, Name/Arity, Name/Arity, Unseen, Name/Arity]).

% The option pattern of a statement stands for every grounding: its arguments are distinct
% variables (go_to(X)).
every_grounding(Option) :-
    Option =.. [_|Args],
    maplist(var, Args),
    term_variables(Args, Vars),
    same_length(Args, Vars).

% Text is a literal that statement Id brings into the closure of a grounding of Option and
% that the network of Name/Arity does not see.
statement_unseen(D, Slots, Id, Option, Name/Arity, Text) :-
    (   ground(Option)
    ->  Grounding = Option
    ;   limit(1000, layout_grounding(D, Slots, Name/Arity, Grounding)),
        subsumes_term(Option, Grounding)
    ),
    statement_closure(D, Id, Grounding, Brought),
    option_unseen_literals(D, Slots, Grounding, Unseen),
    member(L, Unseen),
    member(B, Brought),
    B =@= L,
    literal_text(L, Text).

% A literal as `hdreprel abstraction` writes it: at(coffee,_).
literal_text(L, Text) :-
    anonymous(L, L1),
    format(string(Text), "~W", [L1, [quoted(true), numbervars(true)]]).

latent_field_problem(D, Codec, Msg) :-
    (   latent_codec(Codec, T)
    ->  \+ (current_predicate(D:latent/1), \+ \+ D:latent(T)),
        message_of(Msg, "latent_field/1 reads ~q, which is not declared with latent/1", [T])
    ;   message_of(Msg, "latent_field(~q) is none of cell(Var, Template, Scale) (Var once in \c
                   Template, Scale a positive integer), flag(Fact) (Fact ground) and \c
                   one_hot(Var, Values, Template) (Var the only variable of Template, Values \c
                   a list of distinct atomic values)", [Codec])
    ).

% latent_codec(+Codec, -Template) is semidet: Codec is a codec a grounding network can read
% (observation.pl, latent_layout/2), and Template the latent fact it reads: a cell, a flag
% or a one-hot value, each of which gives one fact at a time.
latent_codec(Codec, T) :-
    Codec = cell(V, T, S),
    var(V), callable(T), occurrences_of_var(V, T, 1),
    integer(S), S > 0,
    !.
latent_codec(flag(T), T) :-
    callable(T), ground(T),
    !.
latent_codec(one_hot(V, Values, T), T) :-
    var(V), callable(T), term_variables(T, [V1]), V1 == V,
    is_list(Values), Values \== [], maplist(atomic, Values), sort(Values, Sorted),
    same_length(Values, Sorted).

% Task is a compound task of D: some method/4 decomposes it.
compound_task(D, Task) :-
    callable(Task),
    functor(Task, N, A),
    functor(G, N, A),
    \+ \+ clause(D:method(G, _, _, _), true).

% Expanding Subtask leftmost-first, with no option in front, can reach Task's name/arity.
left_reaches(D, Subtask, Task, Seen) :-
    compound_task(D, Subtask),
    functor(Subtask, N, A),
    \+ memberchk(N/A, Seen),
    (   functor(Task, N, A)
    ->  true
    ;   functor(G, N, A),
        clause(D:method(G, _, _, [Next|_]), true),
        left_reaches(D, Next, Task, [N/A|Seen])
    ),
    !.

statement_problem(_, S, Msg) :-
    \+ parts(S, _, _, _),
    !,
    message_of(Msg, "~q is not a D-FOCI statement (Option : Influents +1> Resultant, or Option : Influents -> Resultant)", [S]).
statement_problem(D, S, Msg) :-
    parts(S, Option, Influents, Resultants),
    (   Option \== any,
        \+ primitive_task(D, Option),
        message_of(Msg, "statement for ~q, which is not an option of the domain", [Option])
    ;   append(Influents, Resultants, Ls),
        member(L, Ls),
        literal_problem(D, L, Msg)
    ).

% The parts of a statement, sharing its variables (for messages that name them); no check
% binds any of them.
parts(S, O, I, R) :-
    statement_parts(S, O, I, R, _).

literal_problem(D, L, Msg) :-
    (   var(L)
    ->  Msg = "a variable stands where a literal should be"
    ;   L = img:Latent
    ->  \+ (current_predicate(D:latent/1), \+ \+ D:latent(Latent)),
        message_of(Msg, "latent literal ~q is not declared with latent/1", [L])
    ;   domain_slots(D, Slots),
        literal_kind(D, Slots, L, unknown),
        message_of(Msg, "literal ~q is neither encoded by observation_field/2 nor declared derived, static or latent", [L])
    ).

condition_problem(D, Conds, Msg) :-
    (   is_list(Conds)
    ->  member(C, Conds),
        condition_literal_problem(D, C, Msg)
    ;   message_of(Msg, "conditions must be a list, not ~q", [Conds])
    ).

condition_literal_problem(D, C, Msg) :-
    (   var(C)
    ->  Msg = "a variable stands where a condition should be"
    ;   C = (\+ C1)
    ->  condition_literal_problem(D, C1, Msg)
    ;   C = (C1, C2)
    ->  (   condition_literal_problem(D, C1, Msg)
        ;   condition_literal_problem(D, C2, Msg)
        )
    ;   is_list(C)
    ->  member(C1, C),
        condition_literal_problem(D, C1, Msg)
    ;   C = {Goal}
    ->  \+ callable_in(D, Goal),
        message_of(Msg, "condition {~q} calls an undefined predicate", [Goal])
    ;   domain_slots(D, Slots),
        \+ known_fact(D, Slots, C),
        message_of(Msg, "condition ~q is not a fact of the domain (not encoded, latent, derived or static)", [C])
    ).

callable_in(D, Goal) :-
    callable(Goal),
    (   predicate_property(D:Goal, defined)
    ->  true
    ;   predicate_property(system:Goal, defined)
    ).

undefined_call(D, Callee, Ref) :-
    nb_setval(domain_undefined, []),
    prolog_walk_code([ module(D),
                       undefined(trace),
                       on_trace(note_undefined)
                     ]),
    nb_getval(domain_undefined, Found),
    nb_setval(domain_undefined, []),
    member(Callee-Ref, Found).

:- public note_undefined/3.
note_undefined(Callee, _Caller, clause_term_position(Ref, _)) :-
    !,
    nb_getval(domain_undefined, L0),
    nb_setval(domain_undefined, [Callee-Ref|L0]).
note_undefined(Callee, _Caller, clause(Ref)) :-
    !,
    nb_getval(domain_undefined, L0),
    nb_setval(domain_undefined, [Callee-Ref|L0]).
note_undefined(_, _, _).
