:- module(observation,
          [ observation_layout/3,       % +Domain, +Slots, -Fields
            domain_slots/2,             % +Domain, -Slots
            field_literals/2,           % +Codec, -Literals
            literal_kind/4,             % +Domain, +Slots, +Literal, -Kind
            option_input_fields/5,      % +Domain, +Slots, +Option, -Fields, -Templates
            option_argument_marks/4,    % +Domain, +Slots, +Option, -Marks
            latent_layout/2,            % +Domain, -Fields
            option_latent_fields/3,     % +Domain, +Option, -Fields
            option_hindsight/6,         % +Domain, +Slots, +Option, -Latent, -Fields, -Unless
            option_hindsight/8,         % ... -Unless, -Only, -Drawn
            known_fact/3,               % +Domain, +Slots, +Fact
            layout_grounding/4,         % +Domain, +Slots, +Name/Arity, -Option
            unequal_groundings/5,       % +Domain, +Slots, +Name/Arity, -G1-N1, -G2-N2
            option_unseen_literals/4    % +Domain, +Slots, +Option, -Literals
          ]).

/** <module> How a domain's object vector encodes its structured literals

A domain file declares its observation vector as a sequence of fields,

    observation_field(+Slots, -Codec)

enumerated in vector order for a vector with Slots object slots (taxi: passenger slots;
Craftworld: instance slots per object type). Each Codec says which literals its entries
stand for:

  - `flag(Literal)`: one entry, 1 when Literal holds, else 0;
  - `one_hot(Var, Values, Template)`: one entry per value V of Values, 1 when Template with
    Var = V holds;
  - `cell(Var, Template, Held, Scale)`: two entries for one object instance: ((R+1)/Scale,
    (C+1)/Scale) when Template with Var = cell(R, C) holds, (-1, -1) when Held holds, (0, 0)
    when the instance is absent.

The other literals of a domain are latent (latent/1: the truths behind `img:` literals),
derived (derived/2) or static (static/1). From the declaration alone, any closure turns into
the input of an option's network: option_input_fields/5.

A domain may also say how a grounding network should read its latent facts off the image,

    latent_field(-Codec)

with `cell(Var, Template, Scale)`: two entries ((R+1)/Scale, (C+1)/Scale) for the cell
where Template with Var = cell(R, C) holds, (0, 0) when it holds nowhere; with `flag(Fact)`
(a ground fact): one entry, 1 when Fact holds; with `one_hot(Var, Values, Template)`: one
entry per value, 1 for the value with which Template holds (at most one at a time). The
latent fields of an option are those whose template an `img:` literal of its lifted
closure names: option_latent_fields/3. Training reads the true values from the facts,
acting reads the network's prediction; the image alone is what the agent sees. A latent/1
fact that no latent_field/1 reads is never read off the image by a network: its `img:`
literal reaches an option only through the CNN's embedding of the whole image.
*/

:- use_module(library(lists)).
:- use_module(library(apply)).
:- use_module(library(error)).
:- use_module(library(occurs)).
:- use_module(library(terms)).
:- use_module(dfoci).
:- use_module(state, [domain_static/2]).

%!  observation_layout(+Domain:atom, +Slots:integer, -Fields:list) is det.
%
%   Fields is the vector layout of Domain with Slots object slots: one
%   `field(Index, Offset, Width, Codec)` per declared field, Index and Offset 0-based.
observation_layout(D, Slots, Fields) :-
    must_be(positive_integer, Slots),
    findall(Codec, D:observation_field(Slots, Codec), Codecs),
    layout_(Codecs, 0, 0, Fields).

layout_([], _, _, []).
layout_([Codec|Codecs], Index, Offset, [field(Index, Offset, Width, Codec)|Fields]) :-
    codec_width(Codec, Width),
    succ(Index, Index1),
    Offset1 is Offset + Width,
    layout_(Codecs, Index1, Offset1, Fields).

codec_width(flag(_), 1) :- !.
codec_width(one_hot(_, Values, _), W) :- !, length(Values, W).
codec_width(cell(_, _, _, _), 2) :- !.
codec_width(cell(_, _, _), 2) :- !.
codec_width(Codec, _) :- domain_error(observation_codec, Codec).

%!  domain_slots(+Domain:atom, -Slots:integer) is det.
%
%   Slots is the number of object slots of Domain's default observation vector: its
%   default_slots/1, or 1 where that gives no integer (loading reports it, lint.pl).
domain_slots(D, Slots) :-
    (   catch(D:default_slots(Slots), _, fail), integer(Slots)
    ->  true
    ;   Slots = 1
    ).

%!  field_literals(+Codec, -Literals:list) is det.
%
%   Literals are the templates whose truth the field's entries encode.
field_literals(flag(L), [L]).
field_literals(one_hot(_, _, T), [T]).
field_literals(cell(_, T, Held, _), [T, Held]).
field_literals(cell(_, T, _), [T]).

%!  literal_kind(+Domain:atom, +Slots:integer, +Literal, -Kind) is det.
%
%   Kind classifies a literal template of Domain: `action`, `reward`, `latent` (an `img:`
%   literal), `structured(FieldIndices)` when vector fields encode it, `derived`, `static`,
%   or `unknown` (which a domain check reports).
literal_kind(D, Slots, L, Kind) :-
    literal_kind_(D, Slots, L, Kind0),
    Kind = Kind0.

literal_kind_(_, _, action, action) :- !.
literal_kind_(_, _, reward, reward) :- !.
literal_kind_(_, _, img:_, latent) :- !.
literal_kind_(D, Slots, L, Kind) :-
    observation_layout(D, Slots, Fields),
    literal_fields(Fields, L, Indices),
    (   Indices \== []
    ->  Kind = structured(Indices)
    ;   declared(D, derived(L, _))
    ->  Kind = derived
    ;   declared(D, static(L))
    ->  Kind = static
    ;   Kind = unknown
    ).

literal_fields(Fields, L, Indices) :-
    findall(I,
            ( member(field(I, _, _, Codec), Fields),
              field_literals(Codec, Ls),
              member(FL, Ls),
              \+ FL \= L
            ),
            Indices0),
    sort(Indices0, Indices).

declared(D, Goal) :-
    functor(Goal, Name, Arity),
    current_predicate(D:Name/Arity),
    \+ \+ call(D:Goal).

%!  known_fact(+Domain:atom, +Slots:integer, +Fact) is semidet.
%
%   Fact belongs to the vocabulary of Domain: a vector field encodes it, or it is latent,
%   derived or static. Every fact an environment emits must be known.
known_fact(D, Slots, Fact) :-
    (   declared(D, latent(Fact))
    ->  true
    ;   literal_kind(D, Slots, Fact, Kind),
        Kind \== unknown
    ).

%!  option_input_fields(+Domain:atom, +Slots:integer, +Option, -Fields:list(integer),
%!                      -Templates:list) is det.
%
%   Fields are the indices of the vector fields that form Option's structured input, in the
%   canonical role-first order: first, for each template of the lifted closure that mentions
%   an option argument (in canonical order), the fields it selects for this grounding; then
%   every field selected by the templates that mention no argument, in vector order. Two
%   groundings of one lifted option (drop(p1), drop(p3)) get inputs of the same shape, and no
%   field of an unrelated object appears. Templates are the ground-option templates used.
option_input_fields(D, Slots, Option, Fields, Templates) :-
    input_parts(D, Slots, Option, RoleFields, FreeFields, Templates),
    append(RoleFields, FreeFields, Fields).

%!  option_argument_marks(+Domain:atom, +Slots:integer, +Option, -Marks:list(integer)) is det.
%
%   Marks has one entry per field that option_input_fields/5 selects through a template
%   mentioning no argument: 1 when that field also encodes an argument's literal, else 0. A
%   free template can select the argument's own fields again (Craftworld's go_to(X) reads
%   every at(_, _)): the marks say where, so go_to(wheat) and go_to(axe), which share one
%   network and one layout, are told apart. Taxi's options select no such field: [].
option_argument_marks(D, Slots, Option, Marks) :-
    input_parts(D, Slots, Option, RoleFields, FreeFields, _),
    maplist(argument_mark(RoleFields), FreeFields, Marks).

%!  layout_grounding(+Domain:atom, +Slots:integer, +Name/Arity, -Option) is nondet.
%
%   Option is a grounding of the lifted option Name/Arity that the layout can tell and that
%   could run: each argument ranges over the values its templates in the lifted closure
%   find in the fields (at(P, _) finds p1, p2, ...), and the static conditions of an
%   operator/4 clause of Option (its conditions declared with static/1) have an answer among
%   the file's facts, looked up as the typed closures look them up (dfoci.pl). With
%   `operator(pick(X), [pickable(X), ...], ...)` and pickable(coffee), pickable(mail),
%   pick(office) is none, even where the office has a field. No solution where no template
%   of the lifted closure mentions an argument.
layout_grounding(D, Slots, Name/Arity, Option) :-
    role_literals(D, Slots, Name/Arity, Layout, Markers, RoleLiterals),
    layout_grounding_(D, Layout, Name, Markers, RoleLiterals, Option).

% role_literals(+D, +Slots, +Name/Arity, -Layout, -Markers, -RoleLiterals) is semidet:
% Layout is the layout of D with Slots slots, Markers the role markers of the lifted option
% Name/Arity, and RoleLiterals the templates of its lifted closure that mention one of them;
% fails where none does.
role_literals(D, Slots, Name/Arity, Layout, Markers, RoleLiterals) :-
    observation_layout(D, Slots, Layout),
    lifted_option_closure(D, Name/Arity, Lifted, Literals),
    Lifted =.. [_|Markers],
    include(mentions_role, Literals, RoleLiterals),
    RoleLiterals \== [].

layout_grounding_(D, Layout, Name, Markers, RoleLiterals, Option) :-
    maplist(argument_values(Layout, Markers, RoleLiterals), Markers, Values),
    maplist(member, Args, Values),
    Option =.. [Name|Args],
    static_conditions_hold(D, Option).

% Some operator/4 clause of the ground Option has static conditions that all hold.
static_conditions_hold(D, Option) :-
    \+ \+ ( D:operator(Option, Conds, _, _),
            (   is_list(Conds)
            ->  include(static_condition(D), Conds, Statics),
                maplist(static_fact(D), Statics)
            ;   true                    % lint.pl reports the conditions
            )
          ).

static_condition(D, C) :-
    callable(C),
    C \= (\+ _),
    C \= {_},
    domain_static(D, C).

static_fact(D, L) :-
    call(D:L).

%!  unequal_groundings(+Domain:atom, +Slots:integer, +Name/Arity, -G1-N1, -G2-N2) is semidet.
%
%   Two groundings G1 and G2 of the lifted option Name/Arity read N1 and N2 entries of the
%   object vector through the templates of its lifted closure that mention an argument, and
%   N1 \== N2: one network serves every grounding, so the observation declaration must give
%   each object the argument can name as many entries (Craftworld: three slots of two
%   entries per type). The groundings tried are those the layout can tell that could run
%   (layout_grounding/4, at most 1000): a grounding its operator's static conditions rule
%   out never needs a network input. Fails where every grounding reads as many.
unequal_groundings(D, Slots, Name/Arity, G1-N1, G2-N2) :-
    role_literals(D, Slots, Name/Arity, Layout, Markers, RoleLiterals),
    findall(G-N,
            ( limit(1000, layout_grounding_(D, Layout, Name, Markers, RoleLiterals, G)),
              G =.. [_|Args],
              role_entries(Layout, Markers, Args, RoleLiterals, N)
            ),
            Counted),
    member(G1-N1, Counted),
    member(G2-N2, Counted),
    N1 \== N2,
    !.

% The values a field gives the argument Marker in some role template (the others left free).
argument_values(Layout, Markers, RoleLiterals, Marker, Values) :-
    findall(V,
            ( member(T0, RoleLiterals),
              maplist(free_unless(Marker, V), Markers, Frees),
              ground_roles(Markers, Frees, T0, T),
              member(field(_, _, _, Codec), Layout),
              field_literals(Codec, FLs),
              member(FL, FLs),
              T = FL,
              ground(V)
            ),
            Values0),
    sort(Values0, Values).

free_unless(Marker, V, M, Free) :-
    (   M == Marker -> Free = V ; true ).

role_entries(Layout, Markers, Args, RoleLiterals, N) :-
    maplist(ground_roles(Markers, Args), RoleLiterals, Templates),
    foldl(role_fields(Layout), Templates, []-[], Fields-_),
    foldl(field_width(Layout), Fields, 0, N).

field_width(Layout, I, N0, N) :-
    memberchk(field(I, _, W, _), Layout),
    N is N0 + W.

%!  option_unseen_literals(+Domain:atom, +Slots:integer, +Option, -Literals:list) is det.
%
%   Literals are the literals of the closure of Option (option_relevant_literals/3), in its
%   order, that the network of Option's lifted option does not see. One network serves
%   every grounding and its input comes from the lifted closure (option_input_fields/5,
%   option_latent_fields/3), so a literal only a statement for some groundings brings in
%   (`go_to(door) : [...] -> reward`) reaches no network: a structured literal is unseen
%   where a field that encodes it is not among Option's input fields, any other literal
%   (latent, derived, static, `action`) where no template of the lifted closure, with
%   Option's arguments, unifies with it. [] for a lifted option, and wherever the closure of
%   Option is the lifted one's with Option's arguments.
option_unseen_literals(D, Slots, Option, Unseen) :-
    input_parts(D, Slots, Option, RoleFields, FreeFields, Templates),
    append(RoleFields, FreeFields, Fields),
    option_relevant_literals(D, Option, Literals),
    observation_layout(D, Slots, Layout),
    exclude(seen_literal(Layout, Fields, Templates), Literals, Unseen).

seen_literal(Layout, Fields, Templates, L) :-
    literal_fields(Layout, L, Is),
    (   Is \== []
    ->  subtract(Is, Fields, [])
    ;   member(T, Templates),
        \+ T \= L
    ->  true
    ).

argument_mark(RoleFields, F, M) :-
    (   memberchk(F, RoleFields) -> M = 1 ; M = 0 ).

input_parts(D, Slots, Option, RoleFields, FreeFields, Templates) :-
    must_be(callable, Option),
    observation_layout(D, Slots, Layout),
    functor(Option, Name, Arity),
    lifted_option_closure(D, Name/Arity, Lifted, Literals),
    Lifted =.. [_|Markers],
    Option =.. [_|Args],
    partition(mentions_role, Literals, RoleLiterals, FreeLiterals),
    maplist(ground_roles(Markers, Args), RoleLiterals, RoleTemplates),
    foldl(role_fields(Layout), RoleTemplates, []-[], RoleFieldsRev-_),
    reverse(RoleFieldsRev, RoleFields),
    findall(I,
            ( member(T, FreeLiterals),
              literal_fields(Layout, T, Is),
              member(I, Is)
            ),
            Free0),
    sort(Free0, FreeFields),
    append(RoleTemplates, FreeLiterals, Templates).

%!  latent_layout(+Domain:atom, -Fields:list) is det.
%
%   Fields are Domain's latent fields (latent_field/1) in declaration order, as
%   `field(Index, Offset, Width, Codec)`; [] when the domain declares none.
latent_layout(D, Fields) :-
    (   current_predicate(D:latent_field/1)
    ->  findall(Codec, D:latent_field(Codec), Codecs)
    ;   Codecs = []
    ),
    layout_(Codecs, 0, 0, Fields).

%!  option_latent_fields(+Domain:atom, +Option, -Fields:list(integer)) is det.
%
%   Fields are the indices of the latent fields whose template an `img:` literal of the
%   lifted closure of Option names, in layout order. They mention no option argument, so
%   every grounding of a lifted option reads the same ones.
option_latent_fields(D, Option, Fields) :-
    must_be(callable, Option),
    functor(Option, Name, Arity),
    lifted_option_closure(D, Name/Arity, _, Literals),
    latent_layout(D, Layout),
    findall(I,
            ( member(field(I, _, _, Codec), Layout),
              field_literals(Codec, [T]),
              member(Img, Literals),
              Img = img:L,
              \+ L \= T
            ),
            Fields0),
    sort(Fields0, Fields).

%!  option_hindsight(+Domain:atom, +Slots:integer, +Option, -Latent:integer,
%!                   -Fields:list(integer), -Unless:list(list)) is semidet.
%
%   Option's subgoal can be relabelled in hindsight: its termination condition (the first
%   terminates/2 clause of two conditions and no goals) pairs a latent cell fact with a fact
%   about an option argument at the same cell, go_to(axe): [agent_at(L), at(axe, L)]. Every
%   cell the agent walks into is then the subgoal of a go_to whose axe lay there. Latent is
%   the latent field (latent_layout/2) of the first fact; Fields are the vector fields of the
%   second (the argument's instance slots), with cell codecs of the same scale.
%
%   The argument's cell must matter to nothing but the option's reward. It fails where the
%   cell influences the next value of an `img:` literal in a statement of Option (a rock
%   steers the agent: moving it would change the dynamics). Unless lists the conditions under
%   which reaching the cell has a same-step effect besides (each a list of ground facts, from
%   one same-step statement's other influents): go_to(wheat) has [[holding(axe)]], since
%   walking into wheat with an axe makes bread (and ends make_bread); a relabelled step that
%   reaches the cell where one holds must earn what the environment really pays there
%   (hdreprel.agents.hindsight). It fails where such a condition is not ground or empty (no state
%   could be relabelled safely).
option_hindsight(D, Slots, Option, Latent, Fields, Unless) :-
    option_hindsight(D, Slots, Option, Latent, Fields, Unless, [], _).

%!  option_hindsight(+Domain:atom, +Slots:integer, +Option, -Latent:integer,
%!                   -Fields:list(integer), -Unless:list(list), -Only:list,
%!                   -Drawn:boolean) is semidet.
%
%   As option_hindsight/6, and also for an argument that steers the agent where the domain
%   file says when it does not: `passable(Fact, Conditions)`, Craftworld's
%   `passable(at(rock, _), [holding(hammer)])` (an agent holding a hammer walks into a rock as
%   into an empty cell). Only is that list of ground facts, [] for an argument that steers
%   nothing: a step is relabelled only from a state where every fact of Only holds (the
%   moved argument then changes nothing of the step's dynamics). Drawn is `true` where the
%   domain file declares that the image draws the argument, `drawn(Fact)` (the image of an
%   obstacle shows it on its cell, one pixel per cell): a relabelled step then moves its
%   pixel too (hdreprel.agents.hindsight), else `false`. An argument that steers the agent must be
%   both passable and drawn.
option_hindsight(D, Slots, Option, Latent, Fields, Unless, Only, Drawn) :-
    must_be(callable, Option),
    once(( D:terminates(Option, Conds),
           Conds = [_, _],
           \+ memberchk({_}, Conds)
         )),
    select(LatentFact, Conds, [Fact]),
    declared(D, latent(LatentFact)),
    latent_layout(D, LatentLayout),
    member(field(Latent, _, _, cell(Cell, LatentFact0, Scale)), LatentLayout),
    copy_term(Cell-LatentFact0, Cell1-LatentFact),
    var(Cell1),
    term_variables(Fact, [Shared]),
    Shared == Cell1,
    observation_layout(D, Slots, Layout),
    literal_fields(Layout, Fact, Fields),
    Fields \== [],
    forall(( member(I, Fields), memberchk(field(I, _, _, Codec), Layout) ),
           Codec = cell(_, _, _, Scale)),
    (   steers(D, Option, Fact)
    ->  declared(D, passable(Fact, _)),
        once(D:passable(Fact, Only)),
        is_list(Only), Only \== [], ground(Only),
        declared(D, drawn(Fact))
    ;   Only = []
    ),
    (   declared(D, drawn(Fact)) -> Drawn = true ; Drawn = false ),
    findall(C, side_effect_condition(D, Option, Fact, C), Unless),
    forall(member(C, Unless), ( C \== [], ground(C) )),
    !.

% Fact (a template) is an influent of a next-step statement of Option about an img: literal.
steers(D, Option, Fact) :-
    option_statement(D, Option, Influents, Resultants, next),
    memberchk(img:_, Resultants),
    member(I, Influents),
    \+ I \= Fact,
    !.

% A same-step statement of Option other than a reward statement has an influent that unifies
% with Fact; Conditions are its other influents but the img: literals (true where the agent
% reaches the cell).
side_effect_condition(D, Option, Fact, Conditions) :-
    option_statement(D, Option, Influents, Resultants, same),
    \+ memberchk(reward, Resultants),
    copy_term(Fact, Fact1),
    select(Fact1, Influents, Others),
    exclude(is_img_literal, Others, Conditions).

option_statement(D, Option, Influents, Resultants, Timing) :-
    dfoci_statement(D, _, O, Influents, Resultants, Timing0),
    Timing0 == Timing,
    statement_applies(O, Option).

is_img_literal(img:_).

ground_roles(Markers, Args, T0, T) :-
    mapsubterms(swap_role(Markers, Args), T0, T).

swap_role(Markers, Args, Marker, Arg) :-
    nonvar(Marker),
    role_marker(Marker),
    nth1(I, Markers, M),
    M == Marker,
    !,
    nth1(I, Args, Arg).

% Fields a role template selects, each once, in vector order within the template.
role_fields(Layout, T, Acc0-Seen0, Acc-Seen) :-
    literal_fields(Layout, T, Is),
    exclude(seen_in(Seen0), Is, New),
    reverse(New, NewRev),
    append(NewRev, Acc0, Acc),
    append(Seen0, New, Seen).

seen_in(Seen, I) :-
    memberchk(I, Seen).
