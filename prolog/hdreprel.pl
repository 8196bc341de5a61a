:- module(hdreprel,
          [ load_domain/1,              % +File
            repl/1,                     % +File
            repl_help/1                 % +Domain
          ]).

/** <module> The whole knowledge layer at one prompt

`make repl DOMAIN=taxi` runs `swipl prolog/hdreprel.pl`, loads the domain file with
load_domain/1 and prints repl_help/1: the queries a user wants first. The planner, the D-FOCI
reasoner, the observation declaration and the dynamics check are all imported here.
*/

:- reexport(state).
:- reexport(htn).
:- reexport(dfoci).
:- reexport(observation).
:- reexport(dynamics).
:- reexport(source, [message_text/2]).
:- reexport(lint).
:- reexport(domain, except([load_domain/3])).
:- use_module(domain, [load_domain/3]).
:- use_module(library(lists)).
:- use_module(library(error)).

%!  load_domain(+File) is det.
%
%   Loads a domain file, prints each problem found with its file and line, and raises an
%   error if one was an error (warnings are printed only).
load_domain(File) :-
    load_domain_(File, _).

%!  repl(+File) is det.
%
%   Loads the domain file File and prints the queries to try on it (make repl).
repl(File) :-
    load_domain_(File, D),
    repl_help(D).

load_domain_(File, D) :-
    domain:load_domain(File, D, Problems),
    forall(member(problem(Kind, F, L, Msg), Problems),
           format(user_error, "~w: ~w:~w: ~w~n", [Kind, F, L, Msg])),
    (   memberchk(problem(error, _, _, _), Problems)
    ->  throw(error(domain_error(clean_domain_file, File), _))
    ;   format("Loaded domain ~w from ~w~n", [D, File])
    ).

%!  repl_help(+Domain) is det.
%
%   Prints what to try on Domain: its options and every one of its tasks, then queries with
%   its first task and the first option of that task's plan filled in (where the file has an
%   example_state/2 of the task that has a plan).
repl_help(D) :-
    must_be(atom, D),
    findall(T, D:task(T, _), Tasks),
    findall(N/A, domain_operator(D, N/A), Options),
    atomic_list_concat(Tasks, ', ', TaskList),
    format("~nOptions: ~w.  Tasks: ~w.~n", [Options, TaskList]),
    (   Tasks = [Task|_],
        current_predicate(D:example_state/2),
        once(D:example_state(Task, State)),
        htn_plan(D, State, [Task], [Option|_])
    ->  repl_queries(D, Task, Option)
    ;   format("Domain ~w has no example_state/2 with a plan to show.~n~n", [D])
    ).

repl_queries(D, Task, Option) :-
    format("Queries to try (a state is a list of ground facts):~n"),
    format("  ?- ~w:example_state(~q, S), htn_plan(~w, S, [~w], Plan).~n", [D, Task, D, Task]),
    format("  ?- ~w:example_state(~q, S), htn_expansion(~w, S, [~w], Steps).~n", [D, Task, D, Task]),
    format("  ?- option_closure(~w, ~q, Literals, Fired).~n", [D, Option]),
    format("  ?- dfoci_statement(~w, Id, Option, Influents, Resultants, Timing).~n", [D]),
    format("  ?- ~w:example_state(~q, S), option_terminated(~w, S, ~q).~n~n", [D, Task, D, Option]).
