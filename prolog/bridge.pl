:- module(bridge,
          [ bridge_setup/0,
            handle/2                    % +Request:string, -Reply:string
          ]).

/** <module> The one door between Python and the Prolog knowledge layer

Python (hdreprel/knowledge/engine.py) sends a JSON request as a string and gets a JSON reply as a
string: one call shape, no atoms created per call, nothing for Python to re-parse but JSON.
Every request is answered; a Prolog exception becomes `{"error": {"type": T, "message": M}}`
and never reaches the debugger. While a request runs, its current output goes nowhere and
its current input is empty: whatever a domain file's code would print (only a trusted file's
code may: loading refuses printing, domain.pl) never reaches the program's standard output,
where its JSON goes, and nothing reads its standard input.

Requests (`op` and its fields) and their replies:

  - load {file}                   -> {domain, problems: [{kind, file, line, message}]} (kind
                                      error or warning: only errors make the domain unusable)
  - describe {domain}             -> {domain, file, tasks: [{name, description, ends}],
                                      options, default_slots, events} (ends: a method of
                                      the task has no subtasks, so a plan can say it is done)
  - plan {domain, facts, task, time_limit, explain?} -> {status: plan | no_plan |
                                      time_limit_exceeded, plan: [option], seconds,
                                      expansion: [text] (the methods used, when explain)}
  - plans {domain, facts, task, max, time_limit} -> {status: plans | no_plan |
                                      time_limit_exceeded, complete: bool, plans: [{options:
                                      [option], contexts: [[text]], cells: [[[row, col]]],
                                      start: [[row, col]]}]}
                                      (htn:htn_alternatives/6; contexts: per option, the facts
                                      of the predicted state before it that name its
                                      arguments, as roles P1, P2, ...; cells: the cell(R, C)
                                      those facts hold; start: those the latent facts hold
                                      before the first option)
  - closure {domain, option}      -> {option, ground: bool (false: given with variables,
                                      the lifted option), literals: [literal], fired: [id]}
  - lifted_closure {domain, name, arity} -> {option, ground: false, literals: [literal],
                                      fired: [id]}
  - terminated {domain, option, facts} -> {terminated: bool}
  - terminated_in {domain, option, states: [[fact]]} -> {terminated: [bool]} (one per state)
  - option_status {domain, option, facts} -> {terminated: bool, applicable: bool}
  - groundings {domain, facts, known: [option]} -> {groundings: [[name, [arg], terminated,
                                      applicable]]} (known: ground options to report too)
  - layout {domain, slots}        -> {size, fields: [field]} (field: {index, offset, width,
                                      codec, entries, cell: [before, after], held, scale})
  - input_fields {domain, slots, option} -> {fields: [index], templates: [text],
                                      latent: [index] (its fields of latent_layout),
                                      marks: [0 | 1] (option_argument_marks/4)}
  - outside_input {domain, slots, option} -> {literals: [text]} (the literals of its closure
                                      that its lifted option's network does not see:
                                      option_unseen_literals/4)
  - latent_layout {domain}        -> {size, fields: [field]}
  - hindsight {domain, slots, option} -> {latent: index | null, fields: [index], unless:
                                      [[fact]], only: [fact], drawn: bool} (its subgoal
                                      relabelled from a latent cell, except in states where
                                      one list of unless holds, and only in states where all
                                      of only hold; drawn: the image shows the argument;
                                      null: it cannot be)
  - fact_kinds {domain, slots, facts} -> {kinds: [latent | structured | derived | static |
                                      unknown], one per fact}
  - statements {domain}           -> {statements: [{id, option, influents, resultants, timing}]}
  - moved {domain, facts}         -> {moved: [bool], one per fact} (dynamics:moved_fact/2)
  - explain_step {domain, before, after} -> {explained: bool, option: option | null,
                                      events: [option], changes: [{fact, pattern, change:
                                      added | deleted, others: [option], blocked: [{option,
                                      condition}]}], best: {option, deletes: [text], adds:
                                      [text]} | null} (dynamics:step_explanation/4)
  - effects_unmet {domain, option, start, facts} -> {unmet: [{effect: add | delete, fact}]}

An option is `{name, args: [text], text}`; a literal `{text, kind, fields}`, kind one of
action, latent, structured, derived, static, unknown.
*/

:- use_module(library(lists)).
:- use_module(library(apply)).
:- use_module(library(error)).
:- use_module(library(http/json)).
:- use_module(library(terms)).
:- use_module(library(occurs)).
:- use_module(library(time)).
:- use_module(state).
:- use_module(htn).
:- use_module(dfoci).
:- use_module(observation).
:- use_module(dynamics).
:- use_module(domain, [load_domain/4]).
:- use_module(source, [message_text/2, text_term/2, term_within_depth/2, max_term_depth/1]).

%!  bridge_setup is det.
%
%   Makes the embedded engine safe to drive from a program: an error never switches on the
%   tracer (which would prompt on stdin, or exit 4 without one), and runaway recursion hits a
%   small stack limit fast instead of eating memory.
bridge_setup :-
    set_prolog_flag(debug_on_error, false),
    set_prolog_flag(report_error, false),
    set_prolog_flag(stack_limit, 268435456).

%!  handle(+Request:string, -Reply:string) is det.
handle(Request, Reply) :-
    quietly_answer(Request, Dict),
    with_output_to(string(Reply), json_write_dict(current_output, Dict, [width(0)])).

% The reply to Request, computed with current output into a null stream and current input
% from an empty one.
quietly_answer(Request, Dict) :-
    setup_call_cleanup(quiet_streams(Saved),
                       catch(once(answer(Request, Dict)), E, error_reply(E, Dict)),
                       restore_streams(Saved)).

quiet_streams(streams(Out, In, Null, Empty)) :-
    current_output(Out),
    current_input(In),
    open_null_stream(Null),
    open_string("", Empty),
    set_output(Null),
    set_input(Empty).

restore_streams(streams(Out, In, Null, Empty)) :-
    set_output(Out),
    set_input(In),
    close(Null, [force(true)]),
    close(Empty, [force(true)]).

% A request that does not parse: the error names why and shows its start, never megabytes of it.
not_json(Request, Error) :-
    atom_length(Request, Length),
    Shown is min(Length, 200),
    sub_atom(Request, 0, Shown, _, Start),
    (   Shown < Length -> More = "..." ; More = "" ),
    (   Error = error(resource_error(What), _)
    ->  bridge_error(bad_request, "request of ~D characters is too large to parse (~w): ~w~w",
                     [Length, What, Start, More])
    ;   bridge_error(bad_request, "request is not JSON: ~w~w", [Start, More])
    ).

answer(Request, Reply) :-
    catch(atom_json_dict(Request, Req, [value_string_as(string)]), E,
          not_json(Request, E)),
    field(Req, op, Op),
    query_limit(Op, Req, Limit),
    catch(call_with_time_limit(Limit, known_request(Op, Req, Reply)),
          time_limit_exceeded,
          query_timeout(Op, Req, Limit)).

known_request(Op, Req, Reply) :-
    catch(once_request(Op, Req, Reply), E, request_error(Op, Req, E)).

% An error about a term nested too deep to write (reply_term/2), or one whose own term is
% (a domain rule raised it), names the request; any other is raised on as it is.
request_error(Op, Req, E) :-
    (   E = bridge_error(deep_term, Msg)
    ->  true
    ;   max_term_depth(Max),
        \+ term_within_depth(E, Max)
    ->  message_text(E, Msg)
    ;   throw(E)
    ),
    request_domain(Req, D),
    bridge_error(deep_term, "~w request on ~w: ~w", [Op, D, Msg]).

once_request(Op, Req, Reply) :-
    (   request(Op, Req, Reply)
    ->  true
    ;   bridge_error(bad_request, "unknown request ~w", [Op])
    ).

request_domain(Req, D) :-
    (   get_dict(domain, Req, D) -> true
    ;   get_dict(file, Req, D) -> true
    ;   D = "?"
    ).

%   Every request, loading included, is time-bounded: a rule of a domain file that never
%   ends (a static or derived fact defined by a loop) is an error, not a hung process.
%   The bound is the request's query_limit (seconds; hdreprel/knowledge/engine.py sends
%   one) or 30 s; a plan request gets its own planner time limit on top.
query_limit(Op, Req, Limit) :-
    (   get_dict(query_limit, Req, L0), number(L0), L0 > 0
    ->  L1 = L0
    ;   L1 = 30
    ),
    (   Op == "plan", get_dict(time_limit, Req, T), number(T), T > 0
    ->  Limit is L1 + T
    ;   Limit = L1
    ).

query_timeout(Op, Req, Limit) :-
    request_domain(Req, D),
    bridge_error(time_limit, "~w request on ~w ran past its ~w s limit: a rule of the domain \c
                 file may never end (a static or derived fact defined by a loop?)",
                 [Op, D, Limit]).

request("load", Req, _{domain: D, problems: Ps}) :-
    field(Req, file, File),
    atom_string(FileAtom, File),
    (   get_dict(trusted, Req, true)
    ->  Options = [trusted(true)]
    ;   Options = []
    ),
    load_domain(FileAtom, D, Problems, Options),
    maplist(problem_json, Problems, Ps).
request("describe", Req, _{domain: D, file: File, tasks: Tasks, options: Options,
                           default_slots: Slots, events: Events}) :-
    domain_of(Req, D),
    module_property(D, file(File)),
    findall(_{name: N, description: Desc, ends: Ends},
            ( D:task(N, Desc),
              goal_truth(task_can_end(D, N), Ends)
            ), Tasks),
    findall(_{name: N, arity: A}, domain_operator(D, N/A), Options),
    domain_slots(D, Slots),
    findall(_{name: N, arity: A}, domain_event(D, N/A), Events).
request("plan", Req, Reply) :-
    planning_of(Req, D, Facts, Task, Limit),
    statistics(cputime, T0),
    htn_solve(D, Facts, [Task], Limit, Result),
    statistics(cputime, T1),
    Seconds is T1 - T0,
    (   get_dict(explain, Req, true)
    ->  Explain = true
    ;   Explain = false
    ),
    plan_reply(Result, Explain, D, Facts, Task, Seconds, Reply).
request("plans", Req, _{status: Status, complete: Complete, plans: Plans}) :-
    planning_of(Req, D, Facts, Task, Limit),
    field(Req, max, Max),
    htn_alternatives(D, Facts, [Task], Max, Limit, Result),
    (   Result = plans(Found, Complete)
    ->  Status = plans,
        maplist(alternative_json(D), Found, Plans)
    ;   Status = Result, Complete = true, Plans = []
    ).
request("closure", Req, _{option: OJ, ground: Ground, literals: Ls, fired: Fired}) :-
    domain_of(Req, D),
    option_of(Req, D, Option),
    (   mentions_role(Option)  % given with variables: lifted
    ->  Ground = false
    ;   Ground = true
    ),
    option_closure(D, Option, Literals, Fired),
    domain_slots(D, Slots),
    maplist(literal_json(D, Slots), Literals, Ls),
    option_json(Option, OJ).
request("lifted_closure", Req, _{option: OJ, ground: false, literals: Ls, fired: Fired}) :-
    domain_of(Req, D),
    field(Req, name, NameText),
    field(Req, arity, Arity),
    atom_string(Name, NameText),
    known_option(D, Name/Arity),
    lifted_option_closure(D, Name/Arity, Option, Literals),
    option_closure(D, Option, _, Fired),
    domain_slots(D, Slots),
    maplist(literal_json(D, Slots), Literals, Ls),
    option_json(Option, OJ).
request("terminated", Req, _{terminated: Done}) :-
    domain_of(Req, D),
    option_of(Req, D, Option),
    facts_of(Req, Facts),
    goal_truth(option_terminated(D, Facts, Option), Done).
request("terminated_in", Req, _{terminated: Dones}) :-
    domain_of(Req, D),
    option_of(Req, D, Option),
    field(Req, states, States),
    (   is_list(States)
    ->  maplist(state_terminated(D, Option), States, Dones)
    ;   bridge_error(malformed_fact, "states must be a list of lists of facts", [])
    ).
request("option_status", Req, _{terminated: Done, applicable: Fits}) :-
    domain_of(Req, D),
    option_of(Req, D, Option),
    facts_of(Req, Facts),
    goal_truth(option_terminated(D, Facts, Option), Done),
    goal_truth(option_applicable(D, Facts, Option), Fits).
request("groundings", Req, _{groundings: Gs}) :-
    domain_of(Req, D),
    facts_of(Req, Facts),
    field(Req, known, Texts),
    maplist(ground_option(D), Texts, Known),
    option_groundings(D, Facts, Known, Statuses),
    maplist(grounding_json, Statuses, Gs).
request("layout", Req, _{size: Size, fields: Fs}) :-
    domain_of(Req, D),
    slots_of(Req, Slots),
    observation_layout(D, Slots, Fields),
    layout_json(Fields, Size, Fs).
request("input_fields", Req, _{fields: Fields, templates: Ts, latent: Latent, marks: Marks}) :-
    domain_of(Req, D),
    slots_of(Req, Slots),
    option_of(Req, D, Option),
    option_input_fields(D, Slots, Option, Fields, Templates),
    option_argument_marks(D, Slots, Option, Marks),
    maplist(template_text, Templates, Ts),
    option_latent_fields(D, Option, Latent).
request("outside_input", Req, _{literals: Ts}) :-
    domain_of(Req, D),
    slots_of(Req, Slots),
    option_of(Req, D, Option),
    option_unseen_literals(D, Slots, Option, Literals),
    maplist(template_text, Literals, Ts).
request("latent_layout", Req, _{size: Size, fields: Fs}) :-
    domain_of(Req, D),
    latent_layout(D, Fields),
    layout_json(Fields, Size, Fs).
request("hindsight", Req, _{latent: Latent, fields: Fields, unless: Unless, only: Only,
                            drawn: Drawn}) :-
    domain_of(Req, D),
    slots_of(Req, Slots),
    option_of(Req, D, Option),
    (   option_hindsight(D, Slots, Option, Latent, Fields, Conditions, Only0, Drawn)
    ->  maplist(maplist(template_text), Conditions, Unless),
        maplist(template_text, Only0, Only)
    ;   Latent = null, Fields = [], Unless = [], Only = [], Drawn = false
    ).
request("fact_kinds", Req, _{kinds: Kinds}) :-
    domain_of(Req, D),
    slots_of(Req, Slots),
    facts_of(Req, Facts),
    maplist(fact_kind(D, Slots), Facts, Kinds).
request("statements", Req, _{statements: Ss}) :-
    domain_of(Req, D),
    findall(_{id: Id, option: O, influents: Is, resultants: Rs, timing: T},
            ( dfoci_statement(D, Id, O0, I0, R0, T),
              numbervars(O0-I0-R0, 0, _),
              shared_text(O0, O),
              maplist(shared_text, I0, Is),
              maplist(shared_text, R0, Rs)
            ),
            Ss).

request("moved", Req, _{moved: Moved}) :-
    domain_of(Req, D),
    facts_of(Req, Facts),
    maplist(moved_truth(D), Facts, Moved).
request("explain_step", Req, Reply) :-
    domain_of(Req, D),
    field(Req, before, Before0),
    field(Req, after, After0),
    facts_of(_{facts: Before0}, Before),
    facts_of(_{facts: After0}, After),
    step_explanation(D, Before, After, Explanation),
    explanation_json(Explanation, Reply).
request("effects_unmet", Req, _{unmet: Unmet}) :-
    domain_of(Req, D),
    option_of(Req, D, Option),
    field(Req, start, Start0),
    facts_of(_{facts: Start0}, Start),
    facts_of(Req, Facts),
    option_effects_unmet(D, Start, Facts, Option, Unmet0),
    maplist(unmet_json, Unmet0, Unmet).

state_terminated(D, Option, Texts, Done) :-
    facts_of(_{facts: Texts}, Facts),
    goal_truth(option_terminated(D, Facts, Option), Done).

task_can_end(D, Task) :-
    D:method(Task, _, _, Subtasks),
    Subtasks == [],
    !.

moved_truth(D, Fact, Moved) :-
    goal_truth(moved_fact(D, Fact), Moved).

% A plan as JSON: its options, and for each the facts of the planner's predicted state before
% it that name one of its arguments, the arguments written as roles (P1, P2, ...): what an
% agent ranking plans keys an option's cost on (at(P1,r), dest(P1,g) for pick(p1)).
alternative_json(D, plan(Options, States), _{options: Os, contexts: Cs, cells: Ps,
                                                start: Start}) :-
    maplist(option_json, Options, Os),
    maplist(option_context, Options, States, Cs),
    maplist(option_cells, Options, States, Ps),
    (   States = [S0|_]
    ->  latent_cells(D, S0, Start)
    ;   Start = []
    ).

% The cells the latent facts of State hold: where the agent is when the plan starts.
latent_cells(D, State, Cells) :-
    findall([R, C], ( member(F, State),
                      current_predicate(D:latent/1),
                      \+ \+ D:latent(F),
                      sub_term(cell(R, C), F),
                      integer(R), integer(C)
                    ), Cells).

% The cells, [Row, Col], that the facts of State naming one of Option's arguments hold, in
% the order of the facts: where on the grid the option's argument is (go_to(mail): the
% mail's cell), for a cost that generalises over positions.
option_cells(Option, State, Cells) :-
    Option =.. [_|Args],
    findall([R, C], ( member(F, State),
                      once(( member(A, Args), sub_term(A, F) )),
                      sub_term(cell(R, C), F),
                      integer(R), integer(C)
                    ), Cells).

option_context(Option, State, Texts) :-
    Option =.. [_|Args],
    findall(Text, ( member(F, State),
                    once(( member(A, Args), sub_term(A, F) )),
                    foldl(role_for, Args, F-1, F1-_),
                    template_text(F1, Text)
                  ), Texts0),
    sort(Texts0, Texts).

role_for(Arg, F0-I, F-I1) :-
    mapsubterms(argument_role(Arg, I), F0, F),
    succ(I, I1).

argument_role(Arg, I, T, '$role'(I)) :-
    T == Arg.

% The events of D, as name/arity (none where it declares no event/4).
domain_event(D, Name/Arity) :-
    current_predicate(D:event/4),
    findall(N/A, (D:event(E, _, _, _), functor(E, N, A)), Events0),
    list_to_set(Events0, Events),
    member(Name/Arity, Events).

explanation_json(explained(Op, Events),
                 _{explained: true, option: OJ, events: Es, changes: [], best: null}) :-
    (   Op == none
    ->  OJ = null
    ;   option_json(Op, OJ)
    ),
    maplist(option_json, Events, Es).
explanation_json(unexplained(Changes, Best),
                 _{explained: false, option: null, events: [], changes: Cs, best: BJ}) :-
    maplist(change_json, Changes, Cs),
    (   Best = best(Op, Ds, As)
    ->  option_json(Op, OJ),
        maplist(template_text, Ds, DTs),
        maplist(template_text, As, ATs),
        BJ = _{option: OJ, deletes: DTs, adds: ATs}
    ;   BJ = null
    ).

change_json(change(F, Sign, Others, Blocked),
            _{fact: Text, pattern: Pattern, change: Sign, others: Os, blocked: Bs}) :-
    template_text(F, Text),
    functor(F, Name, Arity),
    functor(General, Name, Arity),
    template_text(General, Pattern),
    maplist(option_json, Others, Os),
    maplist([blocked(O, C), _{option: OJ, condition: CT}]>>( option_json(O, OJ),
                                                            template_text(C, CT) ),
            Blocked, Bs).

unmet_json(Effect, _{effect: Kind, fact: Text}) :-
    Effect =.. [Kind, F],
    template_text(F, Text).

fact_kind(D, Slots, Fact, Kind) :-
    (   current_predicate(D:latent/1),
        \+ \+ D:latent(Fact)
    ->  Kind = latent
    ;   literal_kind(D, Slots, Fact, Kind0),
        (   Kind0 = structured(_)
        ->  Kind = structured
        ;   Kind = Kind0
        )
    ).

plan_reply(plan(Plan), Explain, D, Facts, Task, Seconds,
           _{status: plan, plan: Options, expansion: Steps, seconds: Seconds}) :-
    !,
    maplist(option_json, Plan, Options),
    (   Explain == true,
        htn_expansion(D, Facts, [Task], Expansion)
    ->  maplist(template_text, Expansion, Steps)
    ;   Steps = []
    ).
plan_reply(Status, _, _, _, _, Seconds,
           _{status: Status, plan: [], expansion: [], seconds: Seconds}).

% --- request fields ----------------------------------------------------------------------------

field(Req, Key, Value) :-
    (   get_dict(Key, Req, Value)
    ->  true
    ;   bridge_error(bad_request, "request lacks the field ~w", [Key])
    ).

domain_of(Req, D) :-
    field(Req, domain, Text),
    atom_string(D, Text),
    (   current_module(D),
        current_predicate(D:operator/4)
    ->  true
    ;   bridge_error(no_such_domain, "no domain ~w is loaded", [D])
    ).

% The domain, facts, task and time limit of a planning request.
planning_of(Req, D, Facts, Task, Limit) :-
    domain_of(Req, D),
    facts_of(Req, Facts),
    field(Req, task, TaskText),
    parse_term(TaskText, task, Task),
    known_task(D, Task),
    field(Req, time_limit, Limit).

slots_of(Req, Slots) :-
    field(Req, slots, Slots),
    (   integer(Slots), Slots > 0
    ->  true
    ;   bridge_error(bad_request, "slots must be a positive integer, not ~w", [Slots])
    ).

facts_of(Req, Facts) :-
    field(Req, facts, Texts),
    (   is_list(Texts)
    ->  maplist(parse_fact, Texts, Facts)
    ;   bridge_error(malformed_fact, "facts must be a list of strings", [])
    ).

parse_fact(Text, Fact) :-
    parse_term(Text, fact, Fact),
    (   ground(Fact)
    ->  true
    ;   bridge_error(malformed_fact, "fact ~w is not ground", [Text])
    ).

parse_term(Text, What, Term) :-
    (   string(Text)
    ->  true
    ;   bridge_error(malformed_fact, "~w must be a string, not ~w", [What, Text])
    ),
    text_term(Text, Read),
    (   Read = term(Term)
    ->  true
    ;   Read = deep(_)
    ->  max_term_depth(Max),
        string_length(Text, Length),
        shown_text(Text, Shown),
        bridge_error(malformed_fact, "~w ~w (~D characters) nests deeper than ~D (brackets, \c
                     arguments and operators): no fact, option or task may", [What, Shown, Length, Max])
    ;   Read = error(E),
        message_text(E, Why),
        shown_text(Text, Shown),
        bridge_error(malformed_fact, "~w ~w does not parse: ~w", [What, Shown, Why])
    ),
    (   callable(Term)
    ->  true
    ;   bridge_error(malformed_fact, "~w ~q is not a callable term", [What, Text])
    ).

% Text quoted as a string, its first 60 characters only for a longer one: a message about
% a request's text is one line a person reads, never the whole of a large one.
shown_text(Text, Shown) :-
    string_length(Text, Length),
    (   Length =< 60
    ->  format(string(Shown), "~q", [Text])
    ;   sub_string(Text, 0, 60, _, Start),
        format(string(Shown), "~q...", [Start])
    ).

option_of(Req, D, Option) :-
    field(Req, option, Text),
    option_term(D, Text, Option0),
    bind_roles(Option0, Option).

ground_option(D, Text, Option) :-
    option_term(D, Text, Option),
    (   ground(Option)
    ->  true
    ;   bridge_error(unknown_option, "option ~w is not ground", [Text])
    ).

% An option of D written as text.
option_term(D, Text, Option) :-
    parse_term(Text, option, Option),
    functor(Option, Name, Arity),
    known_option(D, Name/Arity).

% An option given with variables (drop(P)) stands for its lifted form.
bind_roles(Option0, Option) :-
    copy_term(Option0, Option),
    term_variables(Option, Vars),
    foldl(bind_role, Vars, 1, _).

bind_role('$role'(I), I, I1) :-
    succ(I, I1).

known_option(D, Name/Arity) :-
    (   domain_operator(D, Name/Arity)
    ->  true
    ;   findall(T, (domain_operator(D, N/A), format(string(T), "~w/~w", [N, A])), Ts),
        atomic_list_concat(Ts, ', ', Known),
        bridge_error(unknown_option, "~w/~w is not an option of ~w (options: ~w)",
                     [Name, Arity, D, Known])
    ).

known_task(D, Task) :-
    (   \+ \+ D:task(Task, _)
    ->  true
    ;   findall(T, D:task(T, _), Ts),
        atomic_list_concat(Ts, ', ', Known),
        bridge_error(unknown_task, "~q is not a task of ~w (tasks: ~w)", [Task, D, Known])
    ).

% --- replies -----------------------------------------------------------------------------------

% Options are ground here: their texts need none of template_text/2's work (it is most of
% this request's time otherwise).
grounding_json(status(O, Done, Fits), [Name, Args, Done, Fits]) :-
    reply_term(option, O),
    O =.. [Name|Args0],
    maplist([A, T]>>format(string(T), "~q", [A]), Args0, Args).

option_json(Option, _{name: Name, args: Args, text: Text}) :-
    reply_term(option, Option),
    Option =.. [Name|Args0],
    maplist(template_text, Args0, Args),
    template_text(Option, Text).

literal_json(D, Slots, L, _{text: Text, kind: Kind, fields: Fields}) :-
    template_text(L, Text),
    (   mentions_role(L)
    ->  mapsubterms(unbind_role, L, L1),  % a lifted template: its kind, no fields yet
        literal_kind(D, Slots, L1, Kind0),
        Fields = []
    ;   literal_kind(D, Slots, L, Kind0),
        (   Kind0 = structured(Fields)
        ->  true
        ;   Fields = []
        )
    ),
    (   Kind0 = structured(_)
    ->  Kind = structured
    ;   Kind = Kind0
    ).

unbind_role(M, _) :-
    nonvar(M),
    role_marker(M).

% The size of a layout and its fields as JSON.
layout_json(Fields, Size, Fs) :-
    maplist(field_json, Fields, Fs),
    (   last(Fields, field(_, Off, W, _))
    ->  Size is Off + W
    ;   Size = 0
    ).

field_json(field(I, Off, W, Codec), Json) :-
    codec_json(Codec, Json0),
    Json = Json0.put(_{index: I, offset: Off, width: W}).

% A codec as structured JSON: the facts of a flag or one-hot field in entry order; for a
% cell field, its fact's text before and after the cell(R,C) value, the held fact ("" for
% none) and the scale.
codec_json(flag(L), _{codec: flag, entries: [T], cell: [], held: "", scale: 1}) :-
    template_text(L, T).
codec_json(one_hot(V, Values, Template),
           _{codec: one_hot, entries: Entries, cell: [], held: "", scale: 1}) :-
    findall(T, (member(V, Values), template_text(Template, T)), Entries).
codec_json(cell(V, Template, Held, Scale),
           _{codec: cell, entries: [], cell: [Before, After], held: HeldText, scale: Scale}) :-
    cell_text(V, Template, Before, After),
    template_text(Held, HeldText).
codec_json(cell(V, Template, Scale),
           _{codec: cell, entries: [], cell: [Before, After], held: "", scale: Scale}) :-
    cell_text(V, Template, Before, After).

% The text of Template around its cell variable V: at(rock, V) gives "at(rock," and ")".
cell_text(V, Template, Before, After) :-
    copy_term(V-Template, Hole-T),
    Hole = '$hole',
    template_text(T, Text),
    sub_string(Text, B, _, A, "'$hole'"),
    !,
    sub_string(Text, 0, B, _, Before),
    sub_string(Text, _, A, 0, After).

problem_json(problem(Kind, File, Line, Msg0), _{kind: Kind, file: File, line: Line, message: Msg}) :-
    (   string(Msg0)
    ->  Msg = Msg0
    ;   message_text(Msg0, Msg)
    ).

%   Prolog text of a template, variables written as _ and role markers as P1, P2, ...
template_text(T, Text) :-
    reply_term(term, T),
    copy_term(T, T1),
    term_variables(T1, Vars),
    maplist(=('$VAR'('_')), Vars),
    mapsubterms(role_name, T1, T2),
    format(string(Text), "~W", [T2, [quoted(true), numbervars(true), ignore_ops(false)]]).

role_name('$role'(I), '$VAR'(Name)) :-
    integer(I),
    format(atom(Name), "P~w", [I]).

%   Prolog text of a whole statement or term whose variables share: A, B, ...
shared_text(T, Text) :-
    reply_term(term, T),
    copy_term(T, T1),
    numbervars(T1, 0, _),
    format(string(Text), "~W", [T1, [quoted(true), numbervars(true)]]).

%   reply_term(+What, @Term): Term nests no deeper than source:max_term_depth/1, as every
%   term does before it is written into a reply (writing is C recursion, and the engine has
%   no C-stack guard: source.pl); else the request fails with an error naming What and
%   Term's name/arity (a rule of the domain file built it, while planning).
reply_term(What, Term) :-
    max_term_depth(Max),
    (   term_within_depth(Term, Max)
    ->  true
    ;   functor(Term, Name, Arity),
        bridge_error(deep_term, "the ~w ~q of the reply nests deeper than ~D (brackets, \c
                     arguments and operators): a rule of the domain file builds a term that \c
                     deep", [What, Name/Arity, Max])
    ).

% --- errors --------------------------------------------------------------------------------------

bridge_error(Type, Format, Args) :-
    format(string(Msg), Format, Args),
    throw(bridge_error(Type, Msg)).

error_reply(bridge_error(Type, Msg), _{error: _{type: Type, message: Msg}}) :- !.
error_reply(E, _{error: _{type: prolog_error, message: Msg}}) :-
    message_text(E, Msg).
