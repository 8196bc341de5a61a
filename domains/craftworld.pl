:- module(craftworld, []).

/** <module> Craftworld: what the planner, the abstraction reasoner and the agents know

A 10x10 grid with objects of eight types. The agent's position comes only from the image
(latent); every object's position comes from the object vector.

Facts (the vocabulary the environment emits in info["facts"]):

  - at(T, cell(R, C))     an object of type T lies on cell (R, C);
  - holding(T)            the agent holds an object of type T (it has no at/2 fact then);
  - agent_at(cell(R, C))  latent: the agent's cell; only the image shows it.

Interactions (paper eq. 3): walking into a tree or a rock needs a hammer, and turns the tree
into wood and breaks the rock; walking into wheat with an axe makes bread; walking into wood
with a hammer builds a house.

Try, at the prompt of `make repl DOMAIN=craftworld`:

    ?- htn_plan(craftworld, [at(axe, cell(1,1)), at(wheat, cell(5,5))], [make_bread], Plan).
    ?- option_relevant_literals(craftworld, go_to(axe), Literals).
*/

% --- tasks ---------------------------------------------------------------------------------

%!  task(?Name, ?Description) is nondet.
task(make_bread, "Make bread: bring an axe to the wheat").
task(build_house, "Build a house: bring a hammer to the wood").
task(break_rock, "Break a rock: bring a hammer to the rock").

% --- HTN methods ----------------------------------------------------------------------------

%!  method(?Task, ?Name, ?Conditions, ?Subtasks) is nondet.
method(make_bread, use_tool, [holding(axe), at(wheat, _)], [go_to(wheat)]).
method(make_bread, fetch_tool, [\+ holding(_), at(axe, _), at(wheat, _)],
       [go_to(axe), pick(axe), go_to(wheat)]).
method(make_bread, free_hands, [holding(T), {T \== axe}], [drop(T), make_bread]).

method(build_house, use_tool, [holding(hammer), at(wood, _)], [go_to(wood)]).
method(build_house, fetch_tool, [\+ holding(_), at(hammer, _), at(wood, _)],
       [go_to(hammer), pick(hammer), go_to(wood)]).
method(build_house, free_hands, [holding(T), {T \== hammer}], [drop(T), build_house]).

method(break_rock, use_tool, [holding(hammer), at(rock, _)], [go_to(rock)]).
method(break_rock, fetch_tool, [\+ holding(_), at(hammer, _), at(rock, _)],
       [go_to(hammer), pick(hammer), go_to(rock)]).
method(break_rock, free_hands, [holding(T), {T \== hammer}], [drop(T), break_rock]).

% --- options ---------------------------------------------------------------------------------

%!  operator(?Option, ?Conditions, ?Deletes, ?Adds) is nondet.
%
%   The planner's model of the options. drop/1 is ours, not the paper's: it lets a replan
%   recover when the agent picked up the wrong tool. go_to(X) needs X reachable: rocks and
%   trees block the agent unless it holds a hammer. pick(X) applies only where the agent
%   stands on an X: its abstraction (eq. 3) cannot see the agent, so the plan must bring it
%   there, and a pick that wanders off has failed and is replanned.
operator(go_to(X), [at(X, L), \+ blocks(X)], [agent_at(_)], [agent_at(L)]).
operator(go_to(X), [at(X, L), blocks(X), holding(hammer)], [agent_at(_)], [agent_at(L)]).
operator(pick(X), [holdable(X), \+ holding(_), at(X, L), agent_at(L)],
         [at(X, L)], [holding(X)]).
operator(drop(X), [holding(X), agent_at(L)], [holding(X)], [at(X, L)]).

%!  terminates(?Option, ?Conditions) is nondet.
%
%   beta(o): go_to(X) ends when the agent stands on an X. Wheat entered with an axe is bread
%   at once, so no state shows the agent on that wheat; but it ends make_bread, and a task's
%   last option also ends when the environment reports the task done (the executor's rule,
%   not a fact here). A clause "or on what X becomes" would be wrong: it would also hold on
%   a bread that lay there from the start.
terminates(go_to(X), [agent_at(L), at(X, L)]).
terminates(pick(X), [holding(X)]).
terminates(drop(X), [\+ holding(X)]).

% --- what the environment does by itself ------------------------------------------------------

%!  event(?Event, ?Conditions, ?Deletes, ?Adds) is nondet.
%
%   The changes of paper eq. 3, which no option's operator names: the agent walks into the
%   cell (agent_at(L) is where the step took it) and the object there changes.
event(chop(L), [at(tree, L), agent_at(L), holding(hammer)], [at(tree, L)], [at(wood, L)]).
event(bake(L), [at(wheat, L), agent_at(L), holding(axe)], [at(wheat, L)], [at(bread, L)]).
event(build(L), [at(wood, L), agent_at(L), holding(hammer)], [at(wood, L)], [at(house, L)]).
event(break(L), [at(rock, L), agent_at(L), holding(hammer)], [at(rock, L)], []).

% --- D-FOCI statements (paper eq. 3) ----------------------------------------------------------

%!  influence(?Statement) is nondet.
influence(any : [action, img:agent_at(X), holdable(Y), holding(Y)] +1> img:agent_at(X)).
influence(any : [holdable(Y), holding(Y), at(Y, _L)] +1> holding(Y)).
influence(any : [at(rock, _L1), at(tree, _L2)] +1> img:agent_at(_X)).
influence(any : [at(tree, L), img:agent_at(L), holding(hammer)] -> (at(tree, L), at(wood, L))).
influence(any : [at(wheat, L), img:agent_at(L), holding(axe)] -> (at(wheat, L), at(bread, L))).
influence(any : [at(wood, L), img:agent_at(L), holding(hammer)] -> (at(wood, L), at(house, L))).
influence(any : [at(rock, L), img:agent_at(L), holding(hammer)] -> at(rock, L)).
influence(pick(P) : [holding(P)] -> reward).
influence(go_to(P) : [at(P, L), img:agent_at(L)] -> reward).
influence(drop(P) : [holding(P)] -> reward).

% --- literals that are not vector entries ------------------------------------------------------

%!  latent(?Fact) is nondet.
latent(agent_at(_)).

%!  latent_field(?Codec) is nondet.
%
%   How a grounding network reads the latent facts off the image: the agent's cell, as
%   ((row+1)/10, (col+1)/10).
latent_field(cell(L, agent_at(L), 10)).

%!  drawn(?Fact) is nondet.
%
%   What the image draws besides the agent: an obstacle, on its own cell (1.0 there, one
%   pixel per cell). Tools and targets are not drawn.
drawn(at(rock, _)).
drawn(at(tree, _)).

%!  passable(?Fact, ?Conditions) is nondet.
%
%   Where every fact of Conditions holds, the obstacle that Fact places steers nothing: an
%   agent holding a hammer walks into a rock as into an empty cell (and breaks it). Hindsight
%   may then replay go_to(rock) with the rock moved, its pixel with it
%   (observation:option_hindsight/8). Not the tree: a hammer chops it into wood unless three
%   woods exist already, and then it blocks, a condition that no fact here states.
passable(at(rock, _), [holding(hammer)]).

%!  static(?Literal) is nondet.
%
%   Knowledge about types that no observation carries; the facts are below.
static(holdable(_)).
static(blocks(_)).

%!  holdable(?Type) is nondet.
holdable(axe).
holdable(hammer).
holdable(wood).

%!  blocks(?Type) is nondet.
%
%   Types the agent cannot walk into without a hammer.
blocks(rock).
blocks(tree).

% --- observation vector ------------------------------------------------------------------------

%!  default_slots(?Slots) is det.
%
%   Three instance slots per object type.
default_slots(3).

%!  observation_field(+Slots, -Codec) is multi.
%
%   For each type in the order below, Slots instances of two entries each:
%   ((row+1)/10, (col+1)/10) on the map, (-1, -1) when held, (0, 0) when absent.
observation_field(Slots, cell(L, at(Type, L), holding(Type), 10)) :-
    member(Type, [rock, hammer, tree, axe, bread, wood, house, wheat]),
    between(1, Slots, _).

% --- an example for the prompt -------------------------------------------------------------------

%!  example_state(?Task, ?Facts) is nondet.
example_state(Task, [ agent_at(cell(4, 4)), at(rock, cell(0, 1)), at(hammer, cell(2, 7)),
                      at(tree, cell(5, 0)), at(axe, cell(8, 8)), at(bread, cell(9, 2)),
                      at(wood, cell(1, 5)), at(house, cell(6, 6)), at(wheat, cell(3, 9)) ]) :-
    task(Task, _).
