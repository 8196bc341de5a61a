:- module(domain,
          [ load_domain/3,              % +File, -Domain, -Problems
            load_domain/4               % +File, -Domain, -Problems, +Options
          ]).

/** <module> Loading a domain knowledge file safely

A domain file is a module (`:- module(taxi, []).`) that defines

  - task/2            `task(Name, Description)`: the top-level tasks a user may ask for;
  - method/4, operator/4, terminates/2   the HTN knowledge (see htn.pl);
  - influence/1       the D-FOCI statements (see dfoci.pl);
  - observation_field/2, default_slots/1, latent/1   the observation declaration (see
    observation.pl); optionally derived/2, static/1, latent_field/1 and event/4 (what the
    environment changes by itself, see dynamics.pl).

Loading is as safe as reading data. Before anything of the file is loaded, it is read
whole, term by term, as the loader will read it (the operators its module header exports
included), and checked (scan_file/4): a file with a term that does not read (a syntax error),
nests deeper than 1,000 (source:max_term_depth/1) or holds a quasi quotation is refused, and
so is any directive but the module header, a clause of another module's predicate and an
expansion hook. Once loaded, every clause body and every `{Goal}` condition, in a fact or a
rule, must only compute (state:goal_problem/3): library(sandbox)'s safe_goal/1 accepts it
(no shell/1, no halt/0, no file access), and it neither writes nor reads, nor changes the
database, Prolog's flags or its syntax, loads code, stops the engine or catches the request's
time limit; a `{Goal}` built while planning is checked when it is called (state.pl). static/1
may name only the file's own facts and rules (the planner calls static literals), and
default_slots/1 must be a positive integer. The option trusted(true) lifts the directive and
goal checks, not the others, for a file the user vouches for. A file refused once loaded is
unloaded again.

load_domain/3 never prints a tracer prompt and never leaves a half-loaded file unnoticed: the
errors and warnings that loading prints (a syntax error, a singleton variable) are captured
with their file and line, as errors (a domain file loads with no compiler warning), and then
the loaded knowledge is checked for consistency (lint:domain_problem/2), so that everything
wrong with a file comes in one report.
*/

:- use_module(library(lists)).
:- use_module(library(apply)).
:- use_module(library(error)).
:- use_module(library(occurs)).
:- use_module(library(option)).
:- use_module(library(pairs)).
:- use_module(state, [goal_problem/3, goal_problem/4, set_domain_safety/2]).
:- use_module(source, [ read_source_term/3, max_term_depth/1, in_thread/3, named_problems/2,
                        named_text/3, message_of/3, message_text/2 ]).
:- use_module(lint, [domain_problem/2]).

:- dynamic capturing/0.
:- dynamic captured/2.

:- multifile user:message_hook/3.
:- dynamic user:message_hook/3.

% What loading prints is an error whatever its kind: a domain file loads with no compiler
% warning (a singleton variable is a bug), so none is a `warning` problem, which would let
% the file load.
user:message_hook(Term, Kind, Lines) :-
    capturing,
    memberchk(Kind, [error, warning]),
    message_location(Term, File, Line),
    with_output_to(string(Text), print_message_lines(current_output, '', Lines)),
    split_string(Text, "", "\n ", [Message]),
    assertz(captured(Kind, problem(error, File, Line, Message))).

message_location(error(_, file(File, Line, _, _)), File, Line) :- !.
message_location(_, File, Line) :-
    source_location(File, Line),
    !.
message_location(_, '', 0).

%!  load_domain(+File, -Domain:atom, -Problems:list) is det.
%
%   Loads the domain knowledge file File as the module Domain, replacing any file that
%   defined a module of that name before (so an edited copy can be tried; the bridge's
%   handles of the replaced file then refuse to answer); a module name of the engine's is
%   refused. Problems lists
%   `problem(Kind, File, Line, Message)` terms, Kind `error` or `warning`, for everything
%   loading reported and everything lint:domain_problem/2 finds; [] for a clean domain. A
%   domain with an error is not to be used (everything loading prints is one: a syntax
%   error, a singleton variable); one with warnings only is, and its user should see them.
load_domain(File, Domain, Problems) :-
    load_domain(File, Domain, Problems, []).

%!  load_domain(+File, -Domain:atom, -Problems:list, +Options:list) is det.
%
%   As load_domain/3; Options: trusted(Bool), default false. Untrusted, a file that does
%   not read whole, nests a term too deep, or has a directive, is not loaded at all
%   (scan_file/4): Problems names each such term with its line, and nothing of the file has
%   run. One whose clauses may do more than compute (state:goal_problem/3), or whose
%   static/1 names anything but its own predicates, is unloaded again after the check, and
%   so is one that did not load whole. Trusted, only the module header is read first, and a
%   clause may run anything. Domain is '' for a file refused before its module is known (too
%   many brackets, a module header that does not read).
load_domain(File0, Domain, Problems, Options) :-
    must_be(atomic, File0),
    must_be(list, Options),
    absolute_file_name(File0, File, [access(read), file_errors(error)]),
    (   option(trusted(true), Options)
    ->  Trusted = true
    ;   Trusted = false
    ),
    scan_file(File, Trusted, Domain, Unsafe),
    (   Unsafe \== []
    ->  Problems = Unsafe
    ;   load_checked(File, Domain, Trusted, Problems)
    ).

load_checked(File, Domain, Trusted, Problems) :-
    release_module(Domain, File),
    set_domain_safety(Domain, checked([])),  % nothing of an earlier load runs unchecked
    retractall(captured(_, _)),
    % user:File: the module header is read as the scan read it; imports([]): the file's
    % exports (operators included) reach no other module; encoding(utf8): a domain file is
    % UTF-8 text whatever the locale (under LANG=C, a character past ASCII reads wrong)
    setup_call_cleanup(assertz(capturing),
                       catch(load_files(user:File, [ if(true), must_be_module(true),
                                                     imports([]), encoding(utf8) ]),
                             E,
                             assertz(captured(error, problem(error, File, 0, E)))),
                       retractall(capturing)),
    findall(K-P, retract(captured(K, P)), Captured),
    pairs_values(Captured, LoadProblems),
    (   memberchk(error-_, Captured)    % a clause did not load: what follows would mislead
    ->  (   Trusted == true
        ->  true
        ;   unload_file(File)           % its clauses were never checked
        ),
        Problems = LoadProblems
    ;   findall(F, unsafe_knowledge(Domain, File, Trusted, F), Found),
        Found \== [],
        named_problems(Found, Unsafe)
    ->  % nothing of a refused file stays to be called
        unload_file(File),
        append(LoadProblems, Unsafe, Problems)
    ;   (   Trusted == true
        ->  set_domain_safety(Domain, trusted)
        ;   findall(G, ( condition_goal(Domain, _, G),
                         \+ goal_problem(Domain, G, _) ), Goals),
            set_domain_safety(Domain, checked(Goals))
        ),
        % the compiler only warned (a singleton): the file loaded whole, so its knowledge is
        % checked too, and every problem comes in one report
        findall(P, domain_problem(Domain, P), DomainProblems),
        append(LoadProblems, DomainProblems, Problems)
    ).

% What makes loaded knowledge unsafe to use at all, checked before anything of it is
% called: a static/1 declaration of anything but the file's own facts and rules (the
% planner and the reasoner call static literals), and, untrusted, a goal that may do more
% than compute. Found as source:named_problems/2 takes it, which names them all in one
% reading of the file.
unsafe_knowledge(D, File, _, Found) :-
    static_problem(D, File, Found).
unsafe_knowledge(D, File, false, Found) :-
    unsafe_goal(D, File, Found).

%   scan_file(+File, +Trusted, -Domain, -Problems) is det.
%
%   Reads File whole, as load_files/2 will: the module header with the standard syntax,
%   then every term with the operators of the module Domain it declares, its header's op/3
%   exports included (they are declared in Domain here, as the loader would). Problems,
%   `problem(error, File, Line, Message)` terms, name what makes File unsafe to load ([]
%   for a file that may load): a module name of the engine's or the system's, an operator
%   export that cannot be declared, a term that does not read (a syntax error), one that
%   nests deeper than max_term_depth/1, a quasi quotation (its parser runs as the file is
%   read), and, after the module header, a term that loading would run or that would reach
%   outside the domain's module: any directive (`:- Goal`, `?- Goal`) but
%   `:- discontiguous(PIs)`, a clause of another module's predicate (`M:Head`), or an
%   expansion hook (term_expansion/2,4, goal_expansion/2,4). Trusted, only the header is
%   read and checked. A file with more opening brackets than max_file_brackets/1 is refused
%   unread, and so is one whose header does not read, Domain ''. The reading runs in a
%   thread whose C stack has room for as many nested brackets as File holds: the embedded
%   engine has no C-stack guard (pyswip starts it with --nosignals, and the guard is
%   SWI-Prolog's SIGSEGV handler), and reading a term nested some 14,000 deep on its 8 MB
%   stack crashed it.
scan_file(File, Trusted, Domain, Problems) :-
    file_brackets(File, Brackets),
    max_file_brackets(Max),
    (   Brackets > Max
    ->  Domain = '',
        format(string(Message), "the file holds ~D opening brackets, more than a domain \c
               file may (~D): it is not read", [Brackets, Max]),
        Problems = [problem(error, File, 1, Message)]
    ;   CStack is 16 * 1024 * 1024 + Brackets * 2048,  % a level takes some 600 bytes
        in_thread(scan_terms(File, Trusted, Domain, Problems), Domain-Problems, CStack)
    ).

% The number of opening brackets of File: no term can nest deeper than that.
file_brackets(File, N) :-
    setup_call_cleanup(open(File, read, In, [encoding(utf8)]),
                       read_string(In, _, Text),
                       close(In)),
    string_codes(Text, Codes),
    foldl(count_bracket, Codes, 0, N).

count_bracket(C, N0, N) :-
    (   memberchk(C, `([{`)
    ->  N is N0 + 1
    ;   N = N0
    ).

%   max_file_brackets(-Max): a domain file with more opening brackets is refused unread.
max_file_brackets(100000).


scan_terms(File, Trusted, Domain, Problems) :-
    setup_call_cleanup(open(File, read, In, [encoding(utf8)]),
                       scan_stream(In, File, Trusted, Domain, Problems),
                       close(In)).

scan_stream(In, File, Trusted, Domain, Problems) :-
    read_source_term(In, user, Header),
    (   Header = term(Line, (:- module(Domain, Exports)), _),
        atom(Domain)
    ->  scan_module(In, File, Trusted, Domain, Line, Exports, Problems)
    ;   Header \= term(_, _, _),
        Header \== end,
        (   read_problem(Header, Line, Message)
        ;   Header = failed(Line, Message)
        )
    ->  Domain = '',                    % the header does not read: no module is known
        Problems = [problem(error, File, Line, Message)]
    ;   domain_error(domain_file_starting_with_module_declaration, File)
    ).

scan_module(In, File, Trusted, Domain, Line, Exports, Problems) :-
    (   module_name_problem(Domain, Message)
    ->  Problems = [problem(error, File, Line, Message)]
    ;   Trusted == true
    ->  Problems = []
    ;   findall(problem(error, File, Line, Msg), export_problem(Domain, Exports, Msg),
                Problems0),
        (   Problems0 \== []
        ->  Problems = Problems0
        ;   scan_rest(In, File, Domain, Problems)
        )
    ).

% An op/3 export of the module header that cannot be declared in Domain, which is where it
% is declared (as the loader will). Any other export is the loader's business.
export_problem(Domain, Exports, Message) :-
    (   is_list(Exports)
    ->  member(op(P, T, Names), Exports),
        (   ground(op(P, T, Names)),
            (   atom(Names)
            ->  Ns = [Names]
            ;   is_list(Names),
                maplist(atom, Names)
            ->  Ns = Names
            )
        ->  member(N, Ns),
            catch(op(P, T, Domain:N), E, true),
            nonvar(E),
            message_text(E, Why),
            format(string(Message), "the module header exports op(~q, ~q, ~q): ~w",
                   [P, T, N, Why])
        ;   format(string(Message), "the module header exports ~q: an operator export is \c
                   op(Priority, Type, Name) of the module's own operators", [op(P, T, Names)])
        )
    ;   format(string(Message), "the module header's export list ~q is not a list", [Exports])
    ).

scan_rest(In, File, Domain, Problems) :-
    read_source_term(In, Domain, Read),
    (   Read == end
    ->  Problems = []
    ;   Read = failed(Line, Message)       % the stream cannot be read on
    ->  Problems = [problem(error, File, Line, Message)]
    ;   (   read_problem(Read, Line, Message)
        ->  Problems = [problem(error, File, Line, Message)|Problems1]
        ;   Problems = Problems1
        ),
        scan_rest(In, File, Domain, Problems1)
    ).

read_problem(syntax(Line, Message), Line, Message).
read_problem(deep(Line), Line, Message) :-
    max_term_depth(Max),
    format(string(Message), "this term nests more than ~D deep (brackets, arguments and \c
           operators): a domain file holds facts and rules, not data that deep", [Max]).
read_problem(quasi(Line), Line,
             "a quasi quotation: its parser would run as the file is read").
read_problem(term(Line, Term, Names), Line, Message) :-
    unsafe_term_message(Term, Msg),
    named_text(Names, Msg, Message).

% The messages of an unsafe term, Format-Args for named_text/3.
unsafe_term_message((:- discontiguous(_)), _) :-  % a declaration: runs nothing
    !,
    fail.
unsafe_term_message((:- Goal), Message) :-
    !,
    message_of(Message, "directive ~q: a domain file holds facts and rules, and runs \c
           nothing when it loads (--trust-domain lifts this for a file you trust)", [Goal]).
unsafe_term_message((?- Goal), Message) :-
    !,
    unsafe_term_message((:- Goal), Message).
unsafe_term_message(Term, Message) :-
    clause_head(Term, Head),
    (   Head = M:H
    ->  message_of(Message, "~q defines a predicate of module ~q; a domain file \c
               defines its own predicates only", [H, M])
    ;   functor(Head, Name, Arity),
        expansion_hook(Name/Arity)
    ->  message_of(Message, "~q is an expansion hook, which would run code while \c
               files load; a domain file may not define one", [Name/Arity])
    ).

clause_head((Head :- _), Head) :- !.
clause_head((Head --> _), Head) :- !.
clause_head(Head, Head).

expansion_hook(term_expansion/2).
expansion_hook(term_expansion/4).
expansion_hook(goal_expansion/2).
expansion_hook(goal_expansion/4).

%!  unsafe_goal(+Domain, +File, -Found) is nondet.
%
%   Found is `found(error, File, Line, Clause, Message)` (source:named_problems/2) for a
%   clause body of Domain, or a
%   `{Goal}` condition anywhere in one of its clauses, that may do more than compute
%   (state:goal_problem/3: library(sandbox) refuses it, or it writes, reads, changes the
%   database, ...): the planner and the reasoner call these.
unsafe_goal(D, File, found(error, File, Line, Clause, Message)) :-
    condition_goal(D, Ref, Goal, Clause),
    goal_problem(D, Goal, allow, Why),      % lint.pl names undefined predicates
    (   clause_property(Ref, line_count(Line))
    ->  true
    ;   Line = 0
    ),
    message_of(Message, "~q may not run in a domain file: ~w (--trust-domain lifts this \c
               for a file you trust)", [Goal, Why]).

% condition_goal(+Domain, -Ref, -Goal) is nondet: Goal is a `{Goal}` condition written in
% the clause Ref of Domain, in its head or its body (a rule may build a condition list).
condition_goal(D, Ref, Goal) :-
    domain_clause(D, Ref, Head, Body),
    sub_term(Sub, Head-Body),
    compound(Sub),
    Sub = {Goal}.

% condition_goal(+Domain, -Ref, -Goal, -Clause) is nondet: Goal is the body of the clause
% Ref of Domain, or a `{Goal}` written in it; Clause is the clause as clause/3 gives it.
condition_goal(D, Ref, Goal, Clause) :-
    domain_clause(D, Ref, Head, Body),
    (   Body \== true,
        Goal = Body
    ;   sub_term(Sub, Head-Body),
        compound(Sub),
        Sub = {Goal}
    ),
    (   Body == true
    ->  Clause = Head
    ;   Clause = (Head :- Body)
    ).

% A clause of a predicate that Domain defines (not one it imports).
domain_clause(D, Ref, Head, Body) :-
    current_predicate(D:Name/Arity),
    functor(Head, Name, Arity),
    \+ predicate_property(D:Head, imported_from(_)),
    clause(D:Head, Body, Ref).

% static_problem(+Domain, +File, -Found): a static/1 clause of Domain that does not name
% a predicate the file defines, with facts or rules: the planner and the reasoner call a
% static literal (holds/3, the typed closure), so one may name no built-in (shell/1,
% halt/0) or library predicate, and static/1 itself must be facts.
static_problem(D, File, found(error, File, Line, Clause, Msg)) :-
    current_predicate(D:static/1),
    \+ predicate_property(D:static(_), imported_from(_)),
    clause(D:static(L), Body, Ref),
    (   \+ clause_property(Ref, fact)
    ->  Msg = "static/1 is declared with facts, static(Literal), not with rules"
    ;   var(L)
    ->  Msg = "static(_) would declare every literal static: name a predicate of the file"
    ;   \+ callable(L)
    ->  message_of(Msg, "static(~q) does not name a predicate", [L])
    ;   L = _:_
    ->  message_of(Msg, "static(~q) names a predicate of another module: static/1 names \c
               the file's own facts and rules", [L])
    ;   functor(L, Name, Arity),
        functor(Head, Name, Arity),
        \+ own_predicate(D, Head)
    ->  message_of(Msg, "static(~q) names ~q, which the file does not define: static/1 \c
               names the file's own facts and rules, never a built-in or library predicate",
               [L, Name/Arity])
    ),
    (   clause_property(Ref, line_count(Line))
    ->  true
    ;   Line = 0
    ),
    (   Body == true
    ->  Clause = static(L)
    ;   Clause = (static(L) :- Body)
    ).

own_predicate(D, Head) :-
    predicate_property(D:Head, defined),
    predicate_property(D:Head, implementation_module(D)),
    \+ predicate_property(D:Head, imported_from(_)).

% A domain's module may not be one of the engine's or the system's.
module_name_problem(Domain, Message) :-
    (   module_property(Domain, class(Class)),
        Class \== user
    ->  format(string(Message), "module name ~q is taken by a ~w module; give the domain \c
               another name", [Domain, Class])
    ;   Domain == user
    ->  Message = "module name user is Prolog's own; give the domain another name"
    ;   engine_module(Domain)
    ->  format(string(Message), "module name ~q is one of the engine's (prolog/~w.pl); give \c
               the domain another name", [Domain, Domain])
    ).

release_module(Module, File) :-
    (   module_property(Module, file(Other)),
        Other \== File
    ->  unload_file(Other)
    ;   true
    ).

engine_module(Module) :-
    memberchk(Module, [htn, dfoci, bridge, state, observation, source, domain, lint,
                       hdreprel]).
