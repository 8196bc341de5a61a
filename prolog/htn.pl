:- module(htn,
          [ htn_plan/4,                 % +Domain, +Facts, +Tasks, -Plan
            htn_solve/5,                % +Domain, +Facts, +Tasks, +TimeLimit, -Result
            htn_alternatives/6,         % +Domain, +Facts, +Tasks, +Max, +TimeLimit, -Result
            htn_expansion/4,            % +Domain, +Facts, +Tasks, -Steps
            primitive_task/2,           % +Domain, +Task
            domain_operator/2,          % +Domain, ?Name/Arity
            option_terminated/3,        % +Domain, +Facts, +Option
            option_applicable/3,        % +Domain, +Facts, +Option
            option_groundings/4         % +Domain, +Facts, +Known, -Statuses
          ]).

/** <module> A domain-independent HTN planner (SHOP-style, total order)

A domain file describes

  - `method(Task, Name, Conditions, Subtasks)`: Task may be decomposed into the list Subtasks
    when Conditions hold (see state:holds/3);
  - `operator(Option, Conditions, Deletes, Adds)`: the primitive tasks, which are the options
    an RL agent executes; Deletes and Adds are the STRIPS effects the planner assumes;
  - `terminates(Option, Conditions)`: the option's termination condition beta(o) (paper
    Def. 2), tested over the facts of the current state.

Tasks are expanded left to right against a state threaded through the search; methods are
tried in file order and the search backtracks over methods and their bindings, so a domain
written with variables (`at(P, _)`) plans for any number of objects. A plan is the list of
ground options. The planner never names a domain: Domain is the module of a domain file.

    ?- htn_plan(taxi, [at(p1,r), dest(p1,g)], [deliver_all], Plan).
    Plan = [pick(p1), drop(p1)].
*/

:- use_module(library(lists)).
:- use_module(library(error)).
:- use_module(library(time)).
:- use_module(library(solution_sequences)).
:- use_module(library(apply)).
:- use_module(state).

%!  htn_plan(+Domain:atom, +Facts:list, +Tasks:list, -Plan:list) is semidet.
%
%   Plan is the first plan, a list of ground options, that achieves Tasks from the state of
%   Facts. Fails when there is none. Not time-bounded: see htn_solve/5 for that.
htn_plan(D, Facts, Tasks, Plan) :-
    must_be(atom, D),
    must_be(list, Tasks),
    state_from_facts(Facts, S),
    once(seek(D, S, Tasks, 0, Plan, untraced)).

%!  htn_solve(+Domain:atom, +Facts:list, +Tasks:list, +TimeLimit:number, -Result) is det.
%
%   Result is `plan(Plan)`, `no_plan` when the search space is exhausted, or
%   `time_limit_exceeded` when no plan was found within TimeLimit seconds. Every call made
%   for an agent goes through here, so a domain that recurses without end costs at most
%   TimeLimit.
htn_solve(D, Facts, Tasks, TimeLimit, Result) :-
    must_be(number, TimeLimit),
    (   TimeLimit > 0
    ->  true
    ;   domain_error(positive_time_limit, TimeLimit)
    ),
    catch(call_with_time_limit(TimeLimit, solve_(D, Facts, Tasks, Result)),
          time_limit_exceeded,
          Result = time_limit_exceeded).

%!  htn_alternatives(+Domain:atom, +Facts:list, +Tasks:list, +Max:integer,
%!                   +TimeLimit:number, -Result) is det.
%
%   Result is `plans(Plans, Complete)`: Plans the first Max distinct plans of Tasks from the
%   state of Facts, in the order the planner finds them (the first is htn_plan/4's: methods
%   in file order, then their bindings), each `plan(Options, States)` with States the
%   planner's predicted state before each option; Complete is `true` when the search space
%   held no more, `false` when Max or TimeLimit cut it (then Plans is the first plan alone
%   if the time ran out). `no_plan` or `time_limit_exceeded` as htn_solve/5's.
htn_alternatives(D, Facts, Tasks, Max, TimeLimit, Result) :-
    must_be(positive_integer, Max),
    htn_solve(D, Facts, Tasks, TimeLimit, First),
    (   First = plan(_)
    ->  state_from_facts(Facts, S),
        Bound is Max + 1,               % one more than asked tells a cut search from a done one
        catch(( call_with_time_limit(TimeLimit,
                                     findall(P, limit(Bound, distinct(P, seek(D, S, Tasks, 0,
                                                                              P, untraced))),
                                             Found)),
                TimedOut = false
              ),
              time_limit_exceeded,
              ( First = plan(P1), Found = [P1], TimedOut = true )),
        length(Found, N),
        (   TimedOut == true
        ->  Complete = false, Kept = Found
        ;   N > Max
        ->  Complete = false, length(Kept, Max), append(Kept, _, Found)
        ;   Complete = true, Kept = Found
        ),
        maplist(predicted_plan(D, S), Kept, Plans),
        Result = plans(Plans, Complete)
    ;   Result = First
    ).

% A plan with the state the planner predicts before each of its options.
predicted_plan(D, S0, Options, plan(Options, States)) :-
    foldl(predicted_step(D), Options, States, S0, _).

predicted_step(D, Option, S0, S0, S) :-
    once(( D:operator(Option, Conditions, Deletes, Adds),
           holds(D, S0, Conditions) )),
    state_apply(S0, Deletes, Adds, S).

solve_(D, Facts, Tasks, Result) :-
    (   htn_plan(D, Facts, Tasks, Plan)
    ->  Result = plan(Plan)
    ;   Result = no_plan
    ).

%!  htn_expansion(+Domain:atom, +Facts:list, +Tasks:list, -Steps:list) is semidet.
%
%   Steps lists, in order, how the first plan was found: `method(Task, Name)` for each
%   decomposition and `operator(Option)` for each primitive step. For explaining a plan.
htn_expansion(D, Facts, Tasks, Steps) :-
    must_be(atom, D),
    must_be(list, Tasks),
    state_from_facts(Facts, S),
    once(seek(D, S, Tasks, 0, _, traced(Steps))).

%!  primitive_task(+Domain:atom, +Task) is semidet.
%
%   Task is an option: the domain has an operator with its name and arity.
primitive_task(D, Task) :-
    callable(Task),
    functor(Task, Name, Arity),
    functor(Generic, Name, Arity),
    \+ \+ D:operator(Generic, _, _, _).

%!  domain_operator(+Domain:atom, ?Indicator) is nondet.
%
%   Indicator (Name/Arity) is an option of Domain, in file order.
domain_operator(D, Name/Arity) :-
    findall(N/A, (D:operator(Op, _, _, _), functor(Op, N, A)), Ops0),
    list_to_set(Ops0, Ops),
    member(Name/Arity, Ops).

%!  option_terminated(+Domain:atom, +Facts:list, +Option) is semidet.
%
%   The termination condition beta(Option) of Domain holds in the state of Facts.
option_terminated(D, Facts, Option) :-
    state_from_facts(Facts, S),
    terminated_in(D, S, Option).

%!  option_applicable(+Domain:atom, +Facts:list, +Option) is semidet.
%
%   The preconditions of Option's operator hold in the state of Facts: the plan still fits.
%   An executor whose running option stops being applicable (the taxi boarded another
%   passenger than pick(p1)'s) replans.
option_applicable(D, Facts, Option) :-
    state_from_facts(Facts, S),
    applicable_in(D, S, Option).

terminated_in(D, S, Option) :-
    D:terminates(Option, Conditions),
    holds(D, S, Conditions),
    !.

applicable_in(D, S, Option) :-
    D:operator(Option, Conditions, _, _),
    holds(D, S, Conditions),
    !.

%!  option_groundings(+Domain:atom, +Facts:list, +Known:list, -Statuses:list) is det.
%
%   The status, as status(Option, Terminated, Applicable) with true/false flags, of every
%   ground option of Domain whose operator applies in the state of Facts, and of each ground
%   option in Known, in standard order. An agent that shares one network among the
%   groundings of a lifted option learns from the groundings it did not run with these: the
%   ones that applied before a step are Known after it. Each status is tested on the ground
%   option, as option_terminated/3 and option_applicable/3 test it: a condition such as
%   `\+ in_taxi(P)` cannot enumerate the P it holds for.
option_groundings(D, Facts, Known, Statuses) :-
    state_from_facts(Facts, S),
    findall(O, (D:operator(O, C, _, _), holds(D, S, C), ground(O)), Applicable),
    append(Known, Applicable, All),
    sort(All, Options),
    maplist(grounding_status(D, S), Options, Statuses).

grounding_status(D, S, O, status(O, Done, Fits)) :-
    goal_truth(terminated_in(D, S, O), Done),
    goal_truth(applicable_in(D, S, O), Fits).

% The expansion depth bounds recursion in a domain whose methods loop without changing the
% state; the time limit of htn_solve/5 bounds everything else.
max_depth(10000).

% seek(+D, +S0, +Tasks, +Depth, -Plan, ?Trace) is nondet: Plan, the ground options that
% achieve Tasks from S0, found by expanding Tasks left to right, depth-first in file order.
% Trace is `untraced`, or traced(Steps) to have the search record how it found Plan: Steps
% are `method(Task, Name)` for each decomposition and `operator(Option)` for each primitive
% step, in order (step_traced/3).
seek(_, _, [], _, [], Trace) :-
    trace_closed(Trace).
seek(D, S0, [Task|Tasks], Depth0, Plan, Trace0) :-
    expand(D, S0, Task, Depth0, Expansion),
    (   Expansion = primitive(S1)
    ->  Plan = [Task|Plan1],
        step_traced(Trace0, operator(Task), Trace),
        seek(D, S1, Tasks, Depth0, Plan1, Trace)
    ;   Expansion = compound(Subtasks, Name),
        step_traced(Trace0, method(Task, Name), Trace),
        succ(Depth0, Depth),
        append(Subtasks, Tasks, Tasks1),
        seek(D, S0, Tasks1, Depth, Plan, Trace)
    ).

% step_traced(+Trace0, +Step, -Trace): Trace0 records Step, and Trace the steps after it;
% `untraced` records nothing.
step_traced(untraced, _, untraced).
step_traced(traced([Step|Steps]), Step, traced(Steps)).

trace_closed(untraced).
trace_closed(traced([])).

% expand(+D, +S0, +Task, +Depth, -Expansion) is nondet: one way to make progress on Task.
expand(_, _, Task, _, _) :-
    var(Task),
    !,
    instantiation_error(Task).
expand(_, _, Task, Depth, _) :-
    max_depth(Max),
    Depth >= Max,
    !,
    resource_error(htn_expansion_depth(Max, Task)).
expand(D, S0, Task, _, primitive(S)) :-
    primitive_task(D, Task),
    !,
    D:operator(Task, Conditions, Deletes, Adds),
    holds(D, S0, Conditions),
    must_be_ground_step(Task),
    state_apply(S0, Deletes, Adds, S).
expand(D, S0, Task, _, compound(Subtasks, Name)) :-
    (   \+ \+ D:method(Task, _, _, _)
    ->  D:method(Task, Name, Conditions, Subtasks),
        holds(D, S0, Conditions)
    ;   existence_error(task, Task)
    ).

must_be_ground_step(Task) :-
    (   ground(Task)
    ->  true
    ;   domain_error(ground_option_after_preconditions, Task)
    ).
