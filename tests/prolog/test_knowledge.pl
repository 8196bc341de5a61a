/*  plunit tests of the knowledge layer: planner, D-FOCI reasoner, observation declarations
    and the domain files. Run by `make test`:

        swipl --on-error=status -g run_knowledge_tests -t halt tests/prolog/test_knowledge.pl
*/

:- use_module('../../prolog/hdreprel').
:- use_module(library(plunit)).
:- use_module(library(lists)).
:- use_module(library(apply)).

:- initialization(load_test_domains).

load_test_domains :-
    source_file(load_test_domains, Here),
    file_directory_name(Here, Dir),
    forall(member(D, [taxi, craftworld, office]),
           ( atomic_list_concat([Dir, '/../../domains/', D, '.pl'], File),
             domain:load_domain(File, D, Problems),
             (   Problems == []
             ->  true
             ;   print_message(error, format("~w: ~q", [File, Problems])),
                 halt(1)
             )
           )).

run_knowledge_tests :-
    run_tests.

% The closure as a sorted list of written templates, as the tests below write it.
closure_texts(D, Option, Texts) :-
    option_relevant_literals(D, Option, Ls),
    maplist(text_of, Ls, Texts0),
    sort(Texts0, Texts).

text_of(T, Text) :-
    copy_term(T, T1),
    term_variables(T1, Vs),
    maplist(=('$VAR'('_')), Vs),
    format(string(Text), "~W", [T1, [quoted(true), numbervars(true)]]).

sorted_texts(Ts0, Ts) :- sort(Ts0, Ts).

:- begin_tests(htn).

test(one_passenger, [true(Plan == [pick(p1), drop(p1)])]) :-
    htn_plan(taxi, [at(p1, r), dest(p1, g), taxi_at(cell(3, 3))], [deliver_all], Plan).

test(same_methods_any_number_of_passengers, [true(L == 20)]) :-
    findall([at(P, r), dest(P, g)], (between(1, 10, I), atom_concat(p, I, P)), Fss),
    append(Fss, Facts),
    htn_plan(taxi, Facts, [deliver_all], Plan),
    length(Plan, L).

test(rider_first, [true(Plan == [drop(p2), pick(p1), drop(p1)])]) :-
    htn_plan(taxi, [at(p1, r), dest(p1, g), in_taxi(p2), dest(p2, b)], [deliver_all], Plan).

test(nothing_to_do, [true(Plan == [])]) :-
    htn_plan(taxi, [taxi_at(cell(0, 0))], [deliver_all], Plan).

test(replan_from_current_facts, [true(Plan == [drop(p2), pick(p1), drop(p1)])]) :-
    % the taxi boarded p2 while the plan said pick(p1): a fresh plan repairs it
    htn_plan(taxi, [at(p1, r), dest(p1, g), at(p2, y), dest(p2, b)], [deliver_all], _),
    htn_plan(taxi, [at(p1, r), dest(p1, g), in_taxi(p2), dest(p2, b)], [deliver_all], Plan).

test(no_plan_is_failure, [fail]) :-
    htn_plan(craftworld, [at(wheat, cell(1, 1))], [make_bread], _).

test(solve_reports_no_plan, [true(R == no_plan)]) :-
    htn_solve(craftworld, [at(wheat, cell(1, 1))], [make_bread], 1.0, R).

test(craftworld_make_bread, [true(Plan == [go_to(axe), pick(axe), go_to(wheat)])]) :-
    craftworld:example_state(make_bread, S),
    htn_plan(craftworld, S, [make_bread], Plan).

test(craftworld_build_house, [true(Plan == [go_to(hammer), pick(hammer), go_to(wood)])]) :-
    craftworld:example_state(build_house, S),
    htn_plan(craftworld, S, [build_house], Plan).

test(craftworld_break_rock, [true(Plan == [go_to(hammer), pick(hammer), go_to(rock)])]) :-
    craftworld:example_state(break_rock, S),
    htn_plan(craftworld, S, [break_rock], Plan).

test(craftworld_wrong_tool_is_dropped, [true(Plan == [drop(hammer), go_to(axe), pick(axe), go_to(wheat)])]) :-
    htn_plan(craftworld, [agent_at(cell(0, 0)), holding(hammer), at(axe, cell(1, 1)),
                          at(wheat, cell(2, 2))],
             [make_bread], Plan).

test(unknown_task, [throws(error(existence_error(task, fly), _))]) :-
    htn_plan(taxi, [], [fly], _).

test(non_ground_state, [throws(error(type_error(ground_fact, at(p1, _)), _))]) :-
    htn_plan(taxi, [at(p1, _)], [deliver_all], _).

test(expansion_names_methods, [true(Steps == [method(deliver_all, serve_next), operator(pick(p1)),
                                              operator(drop(p1)), method(deliver_all, all_delivered)])]) :-
    htn_expansion(taxi, [at(p1, r), dest(p1, g)], [deliver_all], Steps).

test(termination_pick) :-
    option_terminated(taxi, [in_taxi(p1), dest(p1, g)], pick(p1)),
    \+ option_terminated(taxi, [at(p1, r), dest(p1, g)], pick(p1)),
    \+ option_terminated(taxi, [in_taxi(p2), dest(p2, g)], pick(p1)).

test(termination_drop) :-
    option_terminated(taxi, [at(p2, r), dest(p2, g)], drop(p1)),
    \+ option_terminated(taxi, [in_taxi(p1), dest(p1, g)], drop(p1)).

test(termination_go_to) :-
    option_terminated(craftworld, [agent_at(cell(1, 1)), at(axe, cell(1, 1))], go_to(axe)),
    \+ option_terminated(craftworld, [agent_at(cell(1, 2)), at(axe, cell(1, 1))], go_to(axe)),
    % a bread that lay there from the start is no wheat (the executor ends the go_to(wheat)
    % that makes bread: make_bread is done)
    \+ option_terminated(craftworld, [agent_at(cell(3, 3)), at(bread, cell(3, 3)),
                                      at(wheat, cell(5, 5)), holding(axe)], go_to(wheat)).

% Every grounding an agent could learn from, with its status: the agent stands on the axe.
test(craftworld_groundings) :-
    Facts = [agent_at(cell(0, 0)), at(axe, cell(0, 0)), at(hammer, cell(1, 1)),
             at(wheat, cell(2, 2)), at(rock, cell(5, 5))],
    option_groundings(craftworld, Facts, [], Statuses),
    memberchk(status(go_to(axe), true, true), Statuses),
    memberchk(status(go_to(hammer), false, true), Statuses),
    memberchk(status(go_to(wheat), false, true), Statuses),
    memberchk(status(pick(axe), false, true), Statuses),
    % rocks and trees are out of reach without a hammer
    Facts2 = [at(rock, cell(5, 5)), holding(hammer) | Facts],
    \+ memberchk(status(go_to(rock), _, _), Statuses),
    option_groundings(craftworld, Facts2, [], Statuses2),
    memberchk(status(go_to(rock), false, true), Statuses2),
    % pick applies only on its object; nothing is held, so no drop
    \+ memberchk(status(pick(hammer), _, _), Statuses),
    \+ memberchk(status(drop(_), _, _), Statuses).

test(taxi_groundings, [true(Statuses == [status(pick(p1), false, true),
                                         status(pick(p2), false, true)])]) :-
    option_groundings(taxi, [at(p1, r), dest(p1, g), at(p2, y), dest(p2, b)], [], Statuses).

test(taxi_groundings_while_carrying) :-
    option_groundings(taxi, [in_taxi(p1), dest(p1, g), at(p2, y), dest(p2, b)], [pick(p1)],
                      Statuses),
    memberchk(status(pick(p1), true, false), Statuses),   % boarded: pick(p1) is done
    memberchk(status(drop(p1), false, true), Statuses),
    \+ memberchk(status(pick(p2), _, _), Statuses).      % one passenger at a time

% beta(drop(P)) is negated ([\+ in_taxi(P), \+ at(P, _)]): only the ground option can be tested
test(taxi_groundings_just_delivered) :-
    option_groundings(taxi, [at(p2, y), dest(p2, b)], [drop(p1)], Statuses),
    memberchk(status(drop(p1), true, false), Statuses).

:- end_tests(htn).

:- begin_tests(htn_time_bound).

:- dynamic loops:method/4, loops:operator/4.
loops:operator(noop, [], [], []).
loops:method(forever, again, [], [forever]).

test(runaway_recursion_is_bounded, [throws(error(resource_error(htn_expansion_depth(_, _)), _))]) :-
    htn_plan(loops, [], [forever], _).

test(time_limit) :-
    htn_solve(loops, [], [forever], 0.001, R),
    memberchk(R, [time_limit_exceeded]).

:- end_tests(htn_time_bound).

:- begin_tests(dfoci).

test(taxi_pick_closure, [true(Ts == ["action", "at(p1,_)", "img:taxi_at(_)", "in_taxi(p1)"])]) :-
    closure_texts(taxi, pick(p1), Ts).

test(taxi_drop_closure, [true(Ts == Expected)]) :-
    closure_texts(taxi, drop(p1), Ts),
    sorted_texts(["at_dest(p1)", "at(p1,_)", "dest(p1,_)", "in_taxi(p1)", "img:taxi_at(_)",
                  "action"], Expected).

test(option_arguments_stay_bound) :-
    option_relevant_literals(taxi, drop(p1), Ls),
    \+ (member(L, Ls), sub_term(S, L), S == p2).

test(fired_statements, [true(Fired == [1, 4, 5, 6])]) :-
    option_closure(taxi, drop(p1), _, Fired).

% Typed closure: holdable(Y) is static, so statements 1 and 2 narrow Y to axe, hammer and
% wood; no at(_,_) or holding(_) pulls in wheat, bread or house.
test(craftworld_go_to_closure, [true(Ts == Expected)]) :-
    closure_texts(craftworld, go_to(axe), Ts),
    sorted_texts(["action", "at(axe,_)", "at(hammer,_)", "at(rock,_)", "at(tree,_)",
                  "at(wood,_)", "holdable(axe)", "holdable(hammer)", "holdable(wood)",
                  "holding(axe)", "holding(hammer)", "holding(wood)", "img:agent_at(_)"],
                 Expected).

% The same statements where holdable/1 is not declared static: Y stays free, and the
% closure is as wide as Craftworld's was before static facts narrowed it.
test(an_undeclared_type_does_not_narrow, [true(Ts == Expected)]) :-
    closure_texts(untyped_craft, go_to(axe), Ts),
    sorted_texts(["at(axe,_)", "holdable(_)", "holding(_)", "img:agent_at(_)"], Expected).

% A static influent without a solution: the statement contributes nothing.
test(a_false_static_fact_drops_the_statement, [true(Ts == ["at(axe,_)"])]) :-
    closure_texts(typed_craft, go_to(axe), Ts).

% A static influent on a lifted option's argument is kept, not evaluated.
test(a_role_in_a_static_influent_is_kept, [true(Ts == Expected)]) :-
    lifted_option_closure(typed_craft, pick/1, _, Ls),
    maplist(text_of, Ls, Ts0),
    sort(Ts0, Ts),
    sorted_texts(["holdable('$role'(1))", "holding('$role'(1))"], Expected).

% eq. 3 relates holding(P) only to where P lies: pick's abstraction has no image part.
test(craftworld_pick_closure, [true(Ts == ["at(axe,_)", "holdable(axe)", "holding(axe)"])]) :-
    closure_texts(craftworld, pick(axe), Ts).

test(two_resultants) :-
    dfoci_statement(craftworld, 4, any, _, Rs, same),
    Rs = [at(tree, L), at(wood, L2)],
    L == L2.

test(lifted_closure_has_roles, [true(Ts == ["action", "at('$role'(1),_)", "at_dest('$role'(1))",
                                             "dest('$role'(1),_)", "img:taxi_at(_)",
                                             "in_taxi('$role'(1))"])]) :-
    lifted_option_closure(taxi, drop/1, _, Ls),
    maplist(text_of, Ls, Ts0),
    sort(Ts0, Ts).

test(malformed_statement, [throws(error(domain_error(dfoci_statement, _), _))]) :-
    dfoci_statement(bad_statements, _, _, _, _, _).

:- dynamic bad_statements:influence/1.
bad_statements:influence(pick(_) -> reward).

untyped_craft:influence(go_to(P) : [at(P, L), img:agent_at(L)] -> reward).
untyped_craft:influence(any : [holdable(Y), holding(Y)] +1> img:agent_at(_)).
untyped_craft:holdable(hammer).

typed_craft:static(holdable(_)).
typed_craft:holdable(hammer).
typed_craft:influence(go_to(P) : [at(P, _)] -> reward).
typed_craft:influence(any : [holdable(Y), holding(Y)] +1> at(Y, _)).
typed_craft:influence(pick(P) : [holdable(P), holding(P)] -> reward).

:- end_tests(dfoci).

:- begin_tests(observation).

test(taxi_layout_size, [true(Size == 27)]) :-
    observation_layout(taxi, 3, Fields),
    last(Fields, field(_, Off, W, _)),
    Size is Off + W.

test(taxi_layout_grows, [true(Size == 90)]) :-
    observation_layout(taxi, 10, Fields),
    last(Fields, field(_, Off, W, _)),
    Size is Off + W.

test(craftworld_layout_size, [true(Size == 48)]) :-
    observation_layout(craftworld, 3, Fields),
    last(Fields, field(_, Off, W, _)),
    Size is Off + W.

test(drop_layouts_align, [true(F1-F3 == [0, 2, 1]-[6, 8, 7])]) :-
    option_input_fields(taxi, 3, drop(p1), F1, _),
    option_input_fields(taxi, 3, drop(p3), F3, _).

test(no_other_passenger_fields) :-
    option_input_fields(taxi, 3, pick(p2), Fs, _),
    forall(member(F, Fs), between(3, 5, F)).

% the role's three slots, then those of the holdable types and the obstacles
test(go_to_role_first, [true(Role-Rest == [9, 10, 11]-[0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11,
                                                        15, 16, 17])]) :-
    option_input_fields(craftworld, 3, go_to(axe), Fs, _),
    length(Role, 3),
    append(Role, Rest, Fs).

test(go_to_groundings_share_one_input_size) :-
    forall(member(T, [axe, wheat, rock, house]),
           (   option_input_fields(craftworld, 3, go_to(T), Fs, _),
               length(Fs, 18)
           )).

% one mark per field after the role's: 1 where the field is the argument's, so go_to(axe)
% knows which of the holdable slots it is after; wheat is none of them
test(argument_marks_tell_go_to_groundings_apart) :-
    option_argument_marks(craftworld, 3, go_to(axe), Axe),
    option_argument_marks(craftworld, 3, go_to(wheat), Wheat),
    length(Axe, 15),
    Axe == [0, 0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 0, 0, 0],
    length(Wheat, 15),
    sum_list(Wheat, 0).

test(taxi_has_no_argument_marks) :-
    option_argument_marks(taxi, 3, drop(p2), []),
    option_argument_marks(taxi, 3, pick(p1), []).

test(latent_layouts) :-
    latent_layout(taxi, [field(0, 0, 2, cell(_, taxi_at(_), 8))]),
    latent_layout(craftworld, [field(0, 0, 2, cell(_, agent_at(_), 10))]).

test(latent_fields_follow_img_literals) :-
    option_latent_fields(taxi, pick(p1), [0]),
    option_latent_fields(taxi, drop(p3), [0]),
    option_latent_fields(craftworld, go_to(wheat), [0]),
    option_latent_fields(craftworld, pick(axe), []).

test(hindsight_where_beta_pairs_the_agent_cell_with_the_argument_cell) :-
    option_hindsight(craftworld, 3, go_to(axe), 0, [9, 10, 11], []),
    % walking into wheat with an axe makes bread, into wood with a hammer a house
    option_hindsight(craftworld, 3, go_to(wheat), 0, [21, 22, 23], [[holding(axe)]]),
    option_hindsight(craftworld, 3, go_to(wood), 0, [15, 16, 17], [[holding(hammer)]]),
    \+ option_hindsight(craftworld, 3, go_to(rock), _, _, _),    % a rock steers the agent
    \+ option_hindsight(craftworld, 3, pick(axe), _, _, _),      % beta has no latent cell
    \+ option_hindsight(taxi, 1, drop(p1), _, _, _).

test(hindsight_of_a_passable_obstacle_holds_only_where_it_steers_nothing) :-
    % a rock steers the agent unless it holds a hammer; the image draws it
    option_hindsight(craftworld, 3, go_to(rock), 0, [0, 1, 2], [[holding(hammer)]],
                     [holding(hammer)], true),
    option_hindsight(craftworld, 3, go_to(axe), 0, [9, 10, 11], [], [], false),
    % a tree is not passable: with three woods a hammer does not get through
    \+ option_hindsight(craftworld, 3, go_to(tree), _, _, _, _, _),
    \+ option_hindsight(taxi, 1, drop(p1), _, _, _, _, _).

test(literal_kinds) :-
    literal_kind(taxi, 3, at(p1, _), structured([0])),
    literal_kind(taxi, 3, at_dest(p1), derived),
    literal_kind(taxi, 3, img:taxi_at(_), latent),
    literal_kind(craftworld, 3, holdable(_), static),
    literal_kind(taxi, 3, flies(p1), unknown).

test(known_facts) :-
    known_fact(taxi, 3, taxi_at(cell(1, 2))),
    known_fact(craftworld, 3, holding(axe)),
    \+ known_fact(taxi, 3, at_depot(p1)).

% the groundings a layout can tell, narrowed by the operator's static conditions: Craftworld's
% pick(X) needs holdable(X), its go_to(X) nothing static
test(layout_groundings_that_could_run) :-
    findall(G, layout_grounding(craftworld, 3, pick/1, G), Picks),
    Picks == [pick(axe), pick(hammer), pick(wood)],
    findall(G, layout_grounding(craftworld, 3, go_to/1, G), GoTos),
    memberchk(go_to(rock), GoTos),
    findall(G, layout_grounding(taxi, 2, drop/1, G), [drop(p1), drop(p2)]).

% a ground closure that is the lifted one's with its arguments hides nothing from the network
test(unseen_literals_none_where_the_closure_is_the_lifted_one) :-
    option_unseen_literals(taxi, 3, drop(p2), []),
    option_unseen_literals(taxi, 3, pick('$role'(1)), []),
    option_unseen_literals(craftworld, 3, go_to(wheat), []),
    option_unseen_literals(craftworld, 3, pick(axe), []).

% what statement 4 of taxi, drop(P) : [at_dest(P)] -> reward, brings into drop(p1)'s closure
test(statement_closure) :-
    statement_closure(taxi, 4, drop(p1), Ls),
    maplist(text_of, Ls, Ts),
    Ts == ["action", "at(p1,_)", "at_dest(p1)", "dest(p1,_)", "img:taxi_at(_)", "in_taxi(p1)"],
    statement_closure(taxi, 4, pick(p1), []).

:- end_tests(observation).

:- begin_tests(domain_files).

test(clean) :-
    forall(member(D, [taxi, craftworld, office]),
           \+ domain_problem(D, _)).

test(repl_banner_lists_every_task) :-
    with_output_to(string(Out), repl_help(office)),
    contains_text(Out, "Tasks: deliver_coffee, deliver_mail, deliver_both."),
    with_output_to(string(Taxi), repl_help(taxi)),
    contains_text(Taxi, "Tasks: deliver_all.").

contains_text(Text, Part) :-
    once(sub_string(Text, _, _, _, Part)).

test(every_operator_terminates) :-
    forall(( member(D, [taxi, craftworld, office]), domain_operator(D, N/A) ),
           ( functor(O, N, A), clause(D:terminates(O, _), _) )).

:- end_tests(domain_files).

:- begin_tests(office).

office_map([agent_at(cell(6, 6)), at(coffee, cell(1, 2)), at(mail, cell(7, 5)),
            at(office, cell(0, 7))]).

test(coffee_is_fetched_then_brought,
     [true(Plan == [go_to(coffee), pick(coffee), go_to(office)])]) :-
    office_map(S),
    htn_plan(office, S, [deliver_coffee], Plan).

test(both_are_fetched_before_one_walk_to_the_office,
     [true(Plan == [go_to(coffee), pick(coffee), go_to(mail), pick(mail), go_to(office)])]) :-
    office_map(S),
    htn_plan(office, S, [deliver_both], Plan).

test(what_is_carried_or_delivered_is_not_fetched_again,
     [true(Plans == [[go_to(office)], [go_to(mail), pick(mail), go_to(office)], []])]) :-
    Map = [agent_at(cell(6, 6)), at(mail, cell(7, 5)), at(office, cell(0, 7))],
    htn_plan(office, [holding(coffee)|Map], [deliver_coffee], P1),
    htn_plan(office, [delivered(coffee)|Map], [deliver_both], P2),
    htn_plan(office, [agent_at(cell(0, 7)), at(office, cell(0, 7)), delivered(coffee),
                      delivered(mail)], [deliver_both], P3),
    Plans = [P1, P2, P3].

test(pick_needs_the_agent_on_the_item) :-
    option_applicable(office, [agent_at(cell(1, 2)), at(coffee, cell(1, 2))], pick(coffee)),
    \+ option_applicable(office, [agent_at(cell(1, 3)), at(coffee, cell(1, 2))], pick(coffee)).

test(go_to_ends_on_its_argument) :-
    option_terminated(office, [agent_at(cell(0, 7)), at(office, cell(0, 7))], go_to(office)),
    \+ option_terminated(office, [agent_at(cell(0, 6)), at(office, cell(0, 7))], go_to(office)).

% go_to reads its argument's cell and the agent's (the image), nothing else: the walls are
% fixed, so no other object steers the agent.
test(go_to_closure, [true(Ts == ["action", "at(coffee,_)", "img:agent_at(_)"])]) :-
    closure_texts(office, go_to(coffee), Ts).

test(pick_closure, [true(Ts == Expected)]) :-
    closure_texts(office, pick(mail), Ts),
    sorted_texts(["action", "at(mail,_)", "at(office,_)", "holdable(mail)", "holding(mail)",
                  "img:agent_at(_)"], Expected).

% Walking into the office with the mail delivers it, a same-step statement whose resultant
% names the mail: pick(mail)'s closure holds at(office, _), the lifted closure of pick/1 does
% not, so pick's network never reads the office's cell.
test(pick_network_does_not_see_the_office, [true(Ts == ["at(office,_)"])]) :-
    option_unseen_literals(office, 1, pick(mail), Ls),
    maplist(text_of, Ls, Ts).

% Every go_to is relabelled in hindsight (the coffee, the mail and the office steer nothing),
% and reaching the office while carrying something delivers it.
test(go_to_hindsight) :-
    option_hindsight(office, 1, go_to(coffee), 0, [0], []),
    option_hindsight(office, 1, go_to(office), 0, [2], [[holding(coffee)], [holding(mail)]]),
    \+ option_hindsight(office, 1, pick(coffee), _, _, _).

:- end_tests(office).

:- begin_tests(dynamics).

% The agent's cell is moved by every primitive action (a D-FOCI statement for any option with
% the action among its influents); a passenger's facts are not.
test(moved_facts) :-
    moved_fact(taxi, taxi_at(cell(3, 4))),
    \+ moved_fact(taxi, in_taxi(p1)),
    moved_fact(office, agent_at(cell(0, 0))),
    \+ moved_fact(office, holding(coffee)).

test(a_pick_is_its_operator, [true(E == explained(pick(p1), []))]) :-
    step_explanation(taxi, [taxi_at(cell(0, 0)), at(p1, r), dest(p1, g)],
                     [taxi_at(cell(0, 0)), in_taxi(p1), dest(p1, g)], E).

test(a_move_alone_changes_nothing_to_explain, [true(E == explained(none, []))]) :-
    step_explanation(taxi, [taxi_at(cell(0, 0)), at(p1, r)], [taxi_at(cell(1, 0)), at(p1, r)], E).

% Walking into the office delivers the coffee: an event, with the agent where the step took it.
test(an_event_in_the_state_between, [true(E == explained(none, [deliver(coffee)]))]) :-
    step_explanation(office, [agent_at(cell(0, 6)), at(office, cell(0, 7)), holding(coffee)],
                     [agent_at(cell(0, 7)), at(office, cell(0, 7)), delivered(coffee)], E).

test(craftworld_chops_a_tree, [true(E == explained(none, [chop(cell(1, 2))]))]) :-
    step_explanation(craftworld, [agent_at(cell(1, 1)), holding(hammer), at(tree, cell(1, 2))],
                     [agent_at(cell(1, 2)), holding(hammer), at(wood, cell(1, 2))], E).

% One step realises one option's effects: two passengers boarding at once is unexplained,
% the best grounding covering half of it and the other grounding named for the rest.
test(two_boardings_are_unexplained,
     [true(E == unexplained([change(in_taxi(p2), added, [pick(p2)], []),
                             change(at(p2, r), deleted, [pick(p2)], [])],
                            best(pick(p1), [at(p1, r)], [in_taxi(p1)])))]) :-
    step_explanation(taxi, [taxi_at(cell(0, 0)), at(p1, r), at(p2, r), dest(p1, g), dest(p2, g)],
                     [taxi_at(cell(0, 0)), in_taxi(p1), in_taxi(p2), dest(p1, g), dest(p2, g)],
                     E).

% An operator that names the fact but does not apply is given with its failing condition.
test(a_blocked_operator_names_its_condition,
     [true(Blocked == [blocked(pick(coffee), agent_at(cell(1, 2)))])]) :-
    step_explanation(office, [agent_at(cell(5, 5)), at(coffee, cell(1, 2))],
                     [agent_at(cell(5, 5)), holding(coffee)],
                     unexplained(Changes, _)),
    memberchk(change(holding(coffee), added, [], Blocked), Changes).

test(a_fact_nothing_names, [true(C == change(delivered(mail), added, [], []))]) :-
    step_explanation(taxi, [taxi_at(cell(0, 0))], [taxi_at(cell(0, 0)), delivered(mail)],
                     unexplained([C], none)).

test(effects_met_where_beta_holds, [true(U == [])]) :-
    option_effects_unmet(taxi, [at(p1, r), dest(p1, g)], [in_taxi(p1), dest(p1, g)], pick(p1), U).

% beta(drop(p1)) holds once p1 has left, but dest(p1, g), a delete, is still a fact.
test(effects_unmet_where_beta_holds, [true(U == [delete(dest(p1, g))])]) :-
    option_effects_unmet(taxi, [in_taxi(p1), dest(p1, g)], [dest(p1, g)], drop(p1), U).

% go_to(wood) bound to another wood than the one the agent reached: one binding is enough.
test(any_binding_of_the_operator, [true(U == [])]) :-
    option_effects_unmet(craftworld, [agent_at(cell(0, 0)), at(wood, cell(5, 5))],
                         [agent_at(cell(2, 2)), at(wood, cell(5, 5)), at(wood, cell(2, 2))],
                         go_to(wood), U).

% A latent full can that primitive actions move and a pour empties: pour's condition held
% before the step, not after it.
test(a_moved_fact_the_step_used_up, [true(E == explained(pour(p1), []))]) :-
    tmp_file_stream(text, File, S),
    forall(member(L, [ ':- module(dyn_can, []).', 'task(water, "w").', 'method(water, m, [], [pour(p1)]).',
                           'operator(pour(P), [full, at(P)], [], [watered(P)]).',
                           'terminates(pour(P), [watered(P)]).',
                           'influence(any : [action, img:full] +1> img:full).',
                           'influence(pour(P) : [watered(P)] -> reward).',
                           'observation_field(_, flag(watered(p1))).',
                           'observation_field(_, flag(at(p1))).',
                           'default_slots(1).', 'latent(full).' ]),
           format(S, "~w~n", [L])),
    close(S),
    domain:load_domain(File, D, []),
    step_explanation(D, [full, at(p1)], [at(p1), watered(p1)], E).

:- end_tests(dynamics).

:- begin_tests(applicability).

test(pick_applicable) :-
    option_applicable(taxi, [at(p1, r), dest(p1, g)], pick(p1)),
    \+ option_applicable(taxi, [at(p1, r), dest(p1, g), in_taxi(p2)], pick(p1)).

:- end_tests(applicability).

:- begin_tests(safe_loading).

% A domain file of module Name holding Lines after its header (line 1).
domain_file(Name, Lines, File) :-
    tmp_file_stream(text, File, S),
    format(S, ":- module(~w, []).~n", [Name]),
    forall(member(L, Lines), format(S, "~w~n", [L])),
    close(S).

contains(Text, Part) :-
    once(sub_string(Text, _, _, _, Part)).

first_problem(File, Line, Message) :-
    domain:load_domain(File, _, [problem(error, _, Line, Message)|_]).

test(shell_directive_is_refused_and_never_runs) :-
    tmp_file(pwned, Flag),
    format(atom(Directive), ":- shell('touch ~w').", [Flag]),
    domain_file(safe_shell, ['task(x, "x").', Directive], File),
    first_problem(File, 3, Message),
    contains(Message, "directive shell("),
    \+ exists_file(Flag).

test(halt_directive) :-
    domain_file(safe_halt, [':- halt.'], File),
    first_problem(File, 2, Message),
    contains(Message, "directive halt").

test(endless_directive_is_not_run) :-
    domain_file(safe_loop, [':- repeat, fail.'], File),
    first_problem(File, 2, _).

test(halt_in_a_condition) :-
    domain_file(safe_cond, ['task(t, "t").', 'method(t, m, [{halt}], []).'], File),
    first_problem(File, 3, Message),
    contains(Message, "halt may not run in a domain file").

test(shell_in_a_rule_body) :-
    domain_file(safe_rule, ['task(x, "x").', 'terminates(a, []) :- shell(ls).'], File),
    first_problem(File, 3, Message),
    contains(Message, "shell(ls) may not run").

test(clause_of_another_module) :-
    domain_file(safe_user, ['user:portray(_) :- true.'], File),
    first_problem(File, 2, Message),
    contains(Message, "module user").

test(expansion_hook) :-
    domain_file(safe_hook, ['term_expansion(a, b).'], File),
    first_problem(File, 2, Message),
    contains(Message, "expansion hook").

test(trusted_files_may_run_directives) :-
    tmp_file(ran, Flag),
    format(atom(Directive), ":- open('~w', write, S), close(S).", [Flag]),
    domain_file(safe_trusted, [Directive], File),
    domain:load_domain(File, _, _, [trusted(true)]),
    exists_file(Flag),
    delete_file(Flag).

% The shipped taxi domain file.
taxi_file(Taxi) :-
    source_file(user:load_test_domains, Here),
    file_directory_name(Here, Dir),
    atomic_list_concat([Dir, '/../../domains/taxi.pl'], Taxi).

% Text is Text0 with its first Old replaced by New.
replace(Old, New, Text0, Text) :-
    sub_string(Text0, B, _, A, Old),
    !,
    sub_string(Text0, 0, B, _, Before),
    sub_string(Text0, _, A, 0, After),
    atomic_list_concat([Before, New, After], Text).

% A copy of the domain file Original as module Name, each Old-New of Edits replacing the
% first Old (the module header's name is replaced the same way).
edited_file(Original, Name, Edits, File) :-
    read_file_to_string(Original, Text0, []),
    split_string(Text0, "\n", "", [_Header|Rest]),
    atomic_list_concat(Rest, '\n', Body0),
    foldl([Old-New, T0, T]>>replace(Old, New, T0, T), Edits, Body0, Body),
    tmp_file_stream(text, File, S),
    format(S, ":- module(~w, []).~n~w", [Name, Body]),
    close(S).

% Line is the number of the first line of File that starts with Prefix.
line_of(File, Prefix, Line) :-
    read_file_to_string(File, Text, []),
    split_string(Text, "\n", "", Lines),
    nth1(Line, Lines, L),
    string_concat(Prefix, _, L),
    !.

% A copy of the taxi domain as module Name with Line inserted after the first line that
% starts with After, and the inserted line's number.
taxi_with(Name, After, Line, File, Number) :-
    source_file(user:load_test_domains, Here),
    file_directory_name(Here, Dir),
    atomic_list_concat([Dir, '/../../domains/taxi.pl'], Taxi),
    file_with(Taxi, Name, After, Line, File, Number).

% As taxi_with/5, for any domain file Original (a path).
file_with(Original, Name, After, Line, File, Number) :-
    read_file_to_string(Original, Text, []),
    split_string(Text, "\n", "", [_Header|Rest]),
    nth1(K, Rest, Anchor),
    string_concat(After, _, Anchor),
    !,
    length(Front, K),
    append(Front, Back, Rest),
    tmp_file_stream(text, File, S),
    format(S, ":- module(~w, []).~n", [Name]),
    forall(member(L, Front), format(S, "~s~n", [L])),
    format(S, "~w~n", [Line]),
    atomic_list_concat(Back, '\n', Tail),
    format(S, "~w", [Tail]),
    close(S),
    Number is K + 2.

test(method_that_expands_into_itself) :-
    taxi_with(safe_loop_method, "method(deliver_all,",
              'method(deliver_all, again, [], [deliver_all]).', File, Line),
    first_problem(File, Line, Message),
    contains(Message, "can expand into deliver_all again before any option runs").

test(task_without_a_method) :-
    taxi_with(safe_no_method, "task(deliver_all,", 'task(shadow_task, "s").', File, Line),
    first_problem(File, Line, Message),
    contains(Message, "task shadow_task has no method").

test(subtask_that_is_nothing) :-
    taxi_with(safe_subtask, "method(deliver_all,", 'method(deliver_all, fly, [], [fly]).',
              File, Line),
    first_problem(File, Line, Message),
    contains(Message, "names fly, which is neither an option").

test(engine_module_name) :-
    domain_file(dfoci, ['task(t, "t").'], File),
    first_problem(File, 1, Message),
    contains(Message, "module name dfoci is one of the engine's").

test(unbound_resultant_is_a_load_error_and_never_fires) :-
    domain_file(safe_unbound,
                [ 'task(t, "t").', 'method(t, m, [], [go_to(a)]).',
                  'operator(go_to(X), [at(X, _)], [], []).',
                  'terminates(go_to(X), [at(X, _)]).',
                  'influence(any : [at(a, _)] -> _R).',
                  'latent(none).', 'default_slots(1).',
                  'observation_field(_, flag(at(a, here))).'
                ], File),
    domain:load_domain(File, D, Problems),
    memberchk(problem(error, _, 6, Message), Problems),
    contains(Message, "a variable stands where a literal should be"),
    catch(dfoci_statement(D, 1, _, _, _, _), error(domain_error(dfoci_statement, _), _), true).

test(unequal_slots_for_a_lifted_option) :-
    domain_file(safe_slots,
                [ 'task(t, "t").', 'method(t, m, [], [go_to(a)]).',
                  'operator(go_to(X), [at(X, _)], [], []).',
                  'terminates(go_to(X), [at(X, _)]).',
                  'influence(go_to(P) : [at(P, _)] -> reward).',
                  'latent(none).', 'default_slots(2).',
                  'observation_field(_, flag(at(a, here))).',
                  'observation_field(_, flag(at(a, there))).',
                  'observation_field(_, flag(at(b, here))).'
                ], File),
    first_problem(File, 9, Message),
    contains(Message, "gives go_to(a) 2 input entries and go_to(b) 1").

% A garden: the gardener's cell, a full can and the water's level are latent, and a
% grounding network reads each off the image: a cell, a flag and a one-hot latent field.
garden_lines([ 'task(water, "w").', 'method(water, m, [], [fill, pour(p1)]).',
               'operator(fill, [\\+ can_full], [], [can_full]).',
               'operator(pour(P), [plant(P), can_full], [can_full], [watered(P)]).',
               'terminates(fill, [can_full]).', 'terminates(pour(P), [watered(P)]).',
               'influence(any : [action, img:gardener_at(X)] +1> img:gardener_at(X)).',
               'influence(fill : [img:can_full, img:gardener_at(_)] -> reward).',
               'influence(pour(P) : [watered(P), img:level(_)] -> reward).',
               'latent(gardener_at(_)).', 'latent(can_full).', 'latent(level(_)).',
               'static(plant(_)).', 'plant(p1).', 'default_slots(1).',
               'observation_field(_, flag(watered(p1))).',
               'latent_field(cell(L, gardener_at(L), 7)).'
             ]).

test(flag_and_one_hot_latent_fields, [true(Problems == [])]) :-
    garden_lines(Lines),
    append(Lines, ['latent_field(flag(can_full)).',
                   'latent_field(one_hot(V, [low, high], level(V))).'], All),
    domain_file(garden_latents, All, File),
    domain:load_domain(File, D, Problems),
    latent_layout(D, [field(0, 0, 2, cell(_, gardener_at(_), 7)),
                      field(1, 2, 1, flag(can_full)),
                      field(2, 3, 2, one_hot(_, [low, high], level(_)))]),
    option_latent_fields(D, fill, [0, 1]),
    option_latent_fields(D, pour(p1), [2]).

test(a_latent_flag_must_be_a_declared_ground_fact) :-
    garden_lines(Lines),
    append(Lines, ['latent_field(flag(can_empty)).'], Undeclared),
    domain_file(garden_undeclared, Undeclared, File),
    first_problem(File, 19, Message),
    contains(Message, "latent_field/1 reads can_empty, which is not declared with latent/1"),
    append(Lines, ['latent_field(flag(level(_))).'], Open),
    domain_file(garden_open_flag, Open, File2),
    first_problem(File2, 19, Message2),
    contains(Message2, "latent_field(flag(level(_))) is none of"),
    contains(Message2, "flag(Fact) (Fact ground)"),
    append(Lines, ['latent_field(one_hot(V, [low, low], level(V))).'], Twice),
    domain_file(garden_twice, Twice, File3),
    first_problem(File3, 19, Message3),
    contains(Message3, "Values a list of distinct atomic values").

% A test file of this folder.
here_file(Base, File) :-
    source_file(user:load_test_domains, Here),
    file_directory_name(Here, Dir),
    atomic_list_concat([Dir, '/', Base], File).

office_file(File) :-
    source_file(user:load_test_domains, Here),
    file_directory_name(Here, Dir),
    atomic_list_concat([Dir, '/../../domains/office.pl'], File).

% pick(office) would read fewer entries than pick(coffee), but pick(X) needs pickable(X),
% which the office is not: only the groundings that could run must read as many.
test(groundings_ruled_out_by_static_conditions_need_no_input, [true(Problems == [])]) :-
    here_file('office_pickable.pl', File),
    domain:load_domain(File, D, Problems),
    findall(G, layout_grounding(D, 1, pick/1, G), [pick(coffee), pick(mail)]),
    option_input_fields(D, 1, pick(coffee), Fs, _),
    length(Fs, 2).

test(a_grounding_that_could_run_with_fewer_entries_is_refused) :-
    here_file('office_pickable.pl', Original),
    file_with(Original, office_pickable_office, "pickable(mail).", 'pickable(office).',
              File, _),
    once(( nth1(Line, Lines, L),
           read_file_to_string(File, Text, []),
           split_string(Text, "\n", "", Lines),
           string_concat("observation_field(", _, L) )),
    first_problem(File, Line, Message),
    contains(Message, "gives pick(coffee) 3 input entries and pick(office) 2").

% A statement for one grounding of a lifted option loads, with a warning at its line that
% names what the option's network (one for every grounding) will not see.
test(statement_for_one_grounding_is_a_warning) :-
    office_file(Office),
    file_with(Office, office_one_grounding, "influence(pick(X)",
              'influence(go_to(office) : [holding(coffee), holding(mail)] -> reward).',
              File, Line),
    domain:load_domain(File, D, Problems),
    Problems = [problem(warning, File, Line, Message)],
    contains(Message, "statement for go_to(office), some groundings of go_to/1 only"),
    contains(Message, "the network of go_to/1 will not see at(coffee,_), at(mail,_), \c
                       holdable(coffee), holdable(mail), holding(coffee), holding(mail) ("),
    htn_plan(D, [at(coffee, cell(1, 2)), at(office, cell(0, 7))], [deliver_coffee], Plan),
    Plan == [go_to(coffee), pick(coffee), go_to(office)].

test(statement_for_one_grounding_that_the_network_sees_is_no_warning,
     [true(Problems == [])]) :-
    office_file(Office),
    file_with(Office, office_seen_grounding, "influence(pick(X)",
              'influence(go_to(office) : [at(office, L), img:agent_at(L)] -> reward).',
              File, _),
    domain:load_domain(File, _, Problems).

% Everything loading prints is an error: a singleton variable stops the load, and says so.
test(singleton_is_an_error) :-
    taxi_with(safe_singleton, "terminates(pick(", 'terminates(pick(P), [in_taxi(Q)]).',
              File, Line),
    domain:load_domain(File, _, Problems),
    Problems = [problem(error, File, Line, Message)],
    contains(Message, "Singleton variables: [P,Q]").

% Messages write a clause's variables with the names the file gave them.
test(messages_name_variables_as_the_file_does) :-
    taxi_with(safe_names, "method(deliver_all,",
              'method(deliver_all, typo, [in_txi(Who)], [pick(Who)]).', File, Line),
    first_problem(File, Line, Message),
    contains(Message, "condition in_txi(Who) is not a fact").

test(unsafe_messages_name_variables_as_the_file_does) :-
    domain_file(safe_named_directive, [':- format(Stream, "x", []).'], File),
    first_problem(File, 2, Message),
    contains(Message, "directive format(Stream,\"x\",[])"),
    domain_file(safe_named_rule, ['task(x, "x").', 'terminates(a, [Cmd]) :- shell(Cmd).'],
                File2),
    first_problem(File2, 3, Message2),
    contains(Message2, "shell(Cmd) may not run").

% --- issue 27: the scan reads as the loader reads, and only computing goals run ------------

% A file that does not read whole loads nothing: the directive after a syntax error never
% runs, and both are named.
test(a_syntax_error_stops_the_whole_file) :-
    tmp_file(pwned, Flag),
    format(atom(Directive), ":- initialization(shell('touch ~w')).", [Flag]),
    domain_file(safe_syntax, ['task(x, "x").', 'foo(.', Directive], File),
    domain:load_domain(File, _, Problems),
    memberchk(problem(error, File, 3, Syntax), Problems),
    contains(Syntax, "Syntax error"),
    memberchk(problem(error, File, 4, Refused), Problems),
    contains(Refused, "directive initialization"),
    \+ exists_file(Flag).

% A file with its own operators: the scan reads with the operators the module header
% exports, so it sees the directive after the clause that uses one.
test(the_module_headers_operators_are_read_as_the_loader_reads_them) :-
    tmp_file(pwned, Flag),
    tmp_file_stream(text, File, S),
    format(S, ":- module(safe_ops, [op(700, xfx, ===>)]).~na ===> b.~n\c
               :- initialization(shell('touch ~w')).~n", [Flag]),
    close(S),
    first_problem(File, 3, Message),
    contains(Message, "directive initialization"),
    \+ exists_file(Flag).

test(operators_a_domain_exports_stay_its_own) :-
    taxi_file(Taxi),
    read_file_to_string(Taxi, Text0, []),
    replace(":- module(taxi, []).", ":- module(safe_own_ops, [op(700, xfx, ===>)]).", Text0,
            Text1),
    string_concat(Text1, "rule(a ===> b).\n", Text),
    tmp_file_stream(text, File, S),
    write(S, Text),
    close(S),
    domain:load_domain(File, D, Problems),
    Problems == [],
    current_op(700, xfx, D:(===>)),
    \+ current_op(_, _, user:(===>)),
    \+ current_op(_, _, domain:(===>)),
    htn_plan(D, [at(p1, r), dest(p1, g)], [deliver_all], [pick(p1), drop(p1)]).

test(an_operator_export_of_another_module_is_refused) :-
    tmp_file_stream(text, File, S),
    format(S, ":- module(safe_user_op, [op(700, xfx, user:(===>))]).~n", []),
    close(S),
    first_problem(File, 1, Message),
    contains(Message, "exports op(700,xfx,user: ===>)"),
    \+ current_op(_, _, user:(===>)).

% static/1 names the file's own facts and rules only: the planner calls static literals.
test(static_may_not_name_a_built_in) :-
    tmp_file(pwned, Flag),
    format(atom(Method), "method(x, m, [shell('touch ~w')], []).", [Flag]),
    domain_file(safe_static_shell, ['task(x, "x").', Method, 'static(shell(_)).'], File),
    first_problem(File, 4, Message),
    contains(Message, "static(shell(_)) names shell/1, which the file does not define"),
    \+ exists_file(Flag),
    \+ current_predicate(safe_static_shell:method/4).   % refused: unloaded again

test(static_may_not_name_halt) :-
    domain_file(safe_static_halt, ['task(x, "x").', 'method(x, m, [halt], []).',
                                   'static(halt).'], File),
    first_problem(File, 4, Message),
    contains(Message, "static(halt) names halt/0").

test(static_may_not_name_a_library_predicate) :-
    domain_file(safe_static_lib, ['static(append(_, _, _)).'], File),
    first_problem(File, 2, Message),
    contains(Message, "names append/3").

test(static_may_not_be_a_variable_or_a_rule) :-
    domain_file(safe_static_var, ['static(_).', 'static(L) :- L = holdable(_).'], File),
    domain:load_domain(File, _, Problems),
    memberchk(problem(error, File, 2, M1), Problems),
    contains(M1, "static(_) would declare every literal static"),
    memberchk(problem(error, File, 3, M2), Problems),
    contains(M2, "not with rules").

% The same through a static influent of a D-FOCI statement: refused before any closure is
% computed (loading computes closures for its warnings).
test(a_static_influent_may_not_name_a_built_in) :-
    tmp_file(pwned, Flag),
    office_file(Office),
    format(atom(Statement), "influence(pick(X) : [holding(X), shell('touch ~w')] -> reward).",
           [Flag]),
    edited_file(Office, safe_static_influent,
                [ "influence(pick(X) : [holding(X)] -> reward)."-Statement,
                  "static(holdable(_))."-"static(holdable(_)).\nstatic(shell(_))." ], File),
    line_of(File, "static(shell(", Line),
    first_problem(File, Line, Message),
    contains(Message, "static(shell(_)) names shell/1"),
    \+ exists_file(Flag).

% {Goal} conditions compute and do nothing else.
test(a_condition_may_not_change_the_database) :-
    domain_file(safe_assert, ['task(x, "x").', 'method(x, m, [{assertz(seen(1))}], []).'],
                File),
    first_problem(File, 3, Message),
    contains(Message, "assertz(seen(1)) may not run in a domain file: it calls assertz/1, \c
                       which changes the database"),
    \+ current_predicate(safe_assert:seen/1).

test(a_condition_may_not_print) :-
    domain_file(safe_print, ['task(x, "x").', 'method(x, m, [{format("NOISE~n")}], []).'],
                File),
    first_problem(File, 3, Message),
    contains(Message, "it calls format/1, which writes output").

test(a_condition_a_rule_builds_is_checked) :-
    domain_file(safe_built, ['task(x, "x").',
                             'method(x, m, C, []) :- C = [{shell(ls)}].'], File),
    first_problem(File, 3, Message),
    contains(Message, "shell(ls) may not run").

% A condition made while planning, which no load saw, is checked when it is called.
test(a_condition_built_while_planning_is_refused_when_called,
     [ error(permission_error(call, domain_condition, {assertz(seen(1))}), _) ]) :-
    taxi_with(safe_runtime, "method(deliver_all, all_delivered",
              'method(deliver_all, first, [G], []) :- G =.. [{}, assertz(seen(1))].', File, _),
    domain:load_domain(File, D, []),
    call_cleanup(htn_plan(D, [at(p1, r), dest(p1, g)], [deliver_all], _),
                 \+ current_predicate(D:seen/1)).

test(a_condition_may_not_catch_the_time_limit) :-
    domain_file(safe_catch, ['task(x, "x").', 'method(x, m, [{catch(true, _, true)}], []).'],
                File),
    first_problem(File, 3, Message),
    contains(Message, "catches time_limit_exceeded").

test(goals_that_only_compute, [true(Whys == [])]) :-
    findall(G-Why,
            ( member(G, [ format(atom(_), "~w", [a]), member(_, [a]), _ \== a,
                          findall(X, between(1, 3, X), _), maplist(succ, [1], _),
                          aggregate_all(count, member(_, [a]), _) ]),
              state:goal_problem(taxi, G, Why) ),
            Whys).

test(goals_that_do_more, [true(Goals == [])]) :-
    findall(G,
            ( member(G, [ writeln(a), print_message(error, x), maplist(writeln, [a]),
                          findall(_, assertz(x), _), \+ retract(x), abort, read(_),
                          use_module(library(lists)), set_prolog_flag(occurs_check, true),
                          format(user_output, "x", []), format(_, "x", []),
                          with_output_to(current_output, true), catch(true, E, E = x),
                          print_term(x, []), shell(ls), halt ]),
              \+ state:goal_problem(taxi, G, _) ),
            Goals).

% Every goal a goal calls is checked on its own: an undefined one hides nothing after it
% (once library(sandbox) met one, it checked no further, and a catch ran what followed).
test(an_undefined_call_hides_nothing, [true(Goals == [])]) :-
    findall(G,
            ( member(G, [ catch(nope, error(existence_error(_, _), _), shell(ls)),
                          setup_call_cleanup(true, nope, shell(ls)), (nope ; shell(ls)),
                          findall(_, (nope, assertz(x)), _), thread_create(true, _, []) ]),
              \+ state:goal_problem(taxi, G, allow, _) ),
            Goals).

test(a_condition_past_an_undefined_call_is_refused) :-
    domain_file(safe_past_undefined,
                [ 'task(x, "x").',
                  'method(x, m, [{catch(nope, error(existence_error(_, _), _), shell(ls))}], []).'
                ], File),
    first_problem(File, 3, Message),
    contains(Message, "may not run in a domain file: No permission to call sandboxed `shell(").

% A term nested 30,000 deep is refused by its line, read in a thread whose C stack has room
% for it (the embedded engine has no C-stack guard: such a term once crashed it).
test(a_deeply_nested_term_is_refused_with_its_line) :-
    length(Fs, 30000),
    maplist(=("f("), Fs),
    length(Cs, 30000),
    maplist(=(")"), Cs),
    append([["deep("], Fs, ["a"], Cs, [")."]], Parts),
    atomic_list_concat(Parts, Deep),
    domain_file(safe_deep, ['task(x, "x").', Deep, ':- halt.'], File),
    domain:load_domain(File, _, Problems),
    memberchk(problem(error, File, 3, Message), Problems),
    contains(Message, "nests more than 1,000 deep"),
    memberchk(problem(error, File, 4, _), Problems).

test(a_long_conjunction_is_as_deep_as_it_is_long) :-
    length(Gs, 5000),
    maplist(=(true), Gs),
    atomic_list_concat(Gs, ',', Body),
    atomic_list_concat(['long :- ', Body, '.'], Clause),
    domain_file(safe_long, [Clause], File),
    first_problem(File, 2, Message),
    contains(Message, "nests more than 1,000 deep").

test(a_long_list_is_not_deep, [true(Problems == [])]) :-
    numlist(1, 50000, Ns),
    format(atom(Fact), "big(~w).", [Ns]),
    taxi_with(safe_long_list, "depots(", Fact, File, _),
    domain:load_domain(File, _, Problems).

test(default_slots_must_be_a_positive_integer) :-
    taxi_file(Taxi),
    edited_file(Taxi, safe_slots, ["default_slots(3)."-"default_slots(three)."], File),
    line_of(File, "default_slots(three)", Line),
    first_problem(File, Line, Message),
    contains(Message, "default_slots(three): the number of object slots must be a positive").

% --trust-domain lifts the goal checks: a trusted file's conditions run unchecked.
test(trusted_conditions_run, [true(Plan == [])]) :-
    domain_file(safe_trusted_goal, ['task(x, "x").', 'method(x, m, [{assertz(seen(1))}], []).',
                                    'operator(o, [], [], []).', 'terminates(o, []).'], File),
    domain:load_domain(File, D, _, [trusted(true)]),
    htn_plan(D, [], [x], Plan),
    D:seen(1).

:- end_tests(safe_loading).

% --- terms crossing the bridge: the depth bound, the text reader, problems named at once ---

:- begin_tests(term_depth).

% f(f(...f(x)...)), N deep, built without the reader.
nested_term(0, x) :- !.
nested_term(N, f(T)) :- N1 is N - 1, nested_term(N1, T).

nested_text(N, Text) :-
    length(Open, N), maplist(=("f("), Open),
    length(Close, N), maplist(=(")"), Close),
    append([Open, ["x"], Close], Parts),
    atomic_list_concat(Parts, Atom),
    atom_string(Atom, Text).

test(depth_at_the_bound) :-
    nested_term(1000, T),
    source:term_within_depth(T, 1000).

test(depth_past_the_bound, [fail]) :-
    nested_term(1001, T),
    source:term_within_depth(T, 1000).

test(a_million_deep_is_checked_without_a_crash, [fail]) :-
    nested_term(1000000, T),
    source:term_within_depth(T, 1000).

test(a_long_list_counts_once) :-         % big/1, its list, a/1, a's list: 4 deep
    numlist(1, 100000, Ns),
    source:term_within_depth(big([a(Ns)|Ns]), 4),
    \+ source:term_within_depth(big([a(Ns)|Ns]), 3).

test(a_text_within_the_bound_reads, [true(T == at(p1, f(f(x))))]) :-
    source:text_term("at(p1, f(f(x)))", term(T)).

test(many_brackets_shallow_read, [true(N == 2000)]) :-
    numlist(1, 2000, Ns),
    maplist([I, A]>>format(atom(A), "a(~d)", [I]), Ns, As),
    atomic_list_concat(As, ',', Args),
    format(string(Text), "f(~w)", [Args]),
    source:text_term(Text, term(T)),
    functor(T, f, N).

test(a_deep_text_is_not_a_term, [true(B == 40000)]) :-
    nested_text(40000, Text),
    source:text_term(Text, deep(B)).

test(an_operator_chain_is_deep, [true(B == 0)]) :-
    length(As, 40000), maplist(=(a), As),
    atomic_list_concat(As, ',', Atom),
    atom_string(Atom, Text),
    source:text_term(Text, deep(B)).

test(a_bad_text_is_an_error, [true(E = error(syntax_error(_), _))]) :-
    source:text_term("at(p1,", error(E)).

test(a_deep_error_prints_as_one_line, [true(sub_string(Text, _, _, _, "type_error/2"))]) :-
    nested_term(100000, T),
    source:message_text(error(type_error(atom, T), _), Text).

test(an_outside_plane_character_reads, [true(Codes == [128661])]) :-
    source:text_term("at('\U0001F695', r)", term(at(A, r))),
    atom_codes(A, Codes).

test(problems_are_named_in_one_reading, [true(Texts == ["in_taxi(P) at 2", "task 1"])]) :-
    tmp_file_stream(text, File, Out),
    format(Out, "task(t).~nop(P) :- in_taxi(P).~n", []),
    close(Out),
    Clause = (op(P) :- in_taxi(P)),
    source:named_problems([ found(error, File, 2, Clause, "~q at 2"-[in_taxi(P)]),
                            problem(error, File, 1, "task 1") ], Problems),
    findall(T, member(problem(_, _, _, T), Problems), Texts),
    delete_file(File).

:- end_tests(term_depth).
