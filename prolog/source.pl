:- module(source,
          [ read_source_term/3,         % +In, +Module, -Read
            max_term_depth/1,           % -Max
            term_within_depth/2,        % @Term, +Max
            text_term/2,                % +Text, -Read
            in_thread/3,                % :Goal, ?Template, +CStack
            source_names/4,             % +File, +Line, ?Clause, -Names
            named_problems/2,           % +Found, -Problems
            named_text/3,               % +Names, +Message, -Text
            message_of/3,               % -Message, +Format, +Args
            message_text/2              % +Message, -Text
          ]).

/** <module> Reading a domain file's terms, and writing messages about its clauses

A domain file is read term by term as the loader reads it (read_source_term/3): with the
syntax of its module, its variable names kept, and a term that nests deeper than
max_term_depth/1 or holds a quasi quotation told apart from one that may load. Safe loading
(domain.pl) reads a file whole this way before anything of it loads; the consistency checks
(lint.pl) read one term again to write a message about a clause with the names the file
gave its variables (source_names/4, named_text/3): `in_txi(P)`, never `in_txi(_12345)`;
named_problems/3 names the clauses of many problems in one reading of the file.

The same depth bound holds for every term that crosses the bridge (bridge.pl): a term read
from a request's text (text_term/2) and a term written into a reply (term_within_depth/2),
because the embedded engine has no C-stack guard. pyswip starts it with `--nosignals`, and
SWI-Prolog's guard is its SIGSEGV handler, so C recursion past the stack, which reading or
writing a term nested some 14,000 deep takes (a term of 40,000 on the command line, or one a
domain rule builds while planning), ends the process with SIGSEGV instead of raising
`resource_error(c_stack)`. The built-ins that walk a term without writing it (unification,
comparison, copy_term/2, ground/1, term_size/2, assert) are iterative and need no bound.
*/

:- use_module(library(apply)).
:- use_module(library(assoc)).
:- use_module(library(lists)).

:- meta_predicate in_thread(0, ?, +).

%!  read_source_term(+In, +Module:atom, -Read) is det.
%
%   Read is the next term of In, read with the syntax of Module as the loader reads it:
%   term(Line, Term, VariableNames), or, for a term that may not load, syntax(Line, Message)
%   (In then stands after it), deep(Line) (it nests deeper than max_term_depth/1) or
%   quasi(Line) (a quasi quotation, whose parser reading would run); failed(Line, Message)
%   when In cannot be read on, and `end` at its end.
read_source_term(In, Module, Read) :-
    line_count(In, Before),
    catch(read_term(In, Term, [ module(Module), term_position(Pos),
                                subterm_positions(Layout), variable_names(Names),
                                quasi_quotations(Quasi), syntax_errors(error) ]),
          E, true),
    (   nonvar(E)
    ->  read_error(E, Before, Read)
    ;   Term == end_of_file
    ->  Read = end
    ;   stream_position_data(line_count, Pos, Line),
        max_term_depth(Max),
        (   Quasi \== []
        ->  Read = quasi(Line)
        ;   \+ layout_within(Layout, Max)
        ->  Read = deep(Line)
        ;   Read = term(Line, Term, Names)
        )
    ).

%!  max_term_depth(-Max:integer) is det.
%
%   Max is the most a term of a domain file may nest, brackets, arguments and operators
%   counted (a list counts once, however long).
max_term_depth(1000).

%!  term_within_depth(@Term, +Max:integer) is semidet.
%
%   Term nests at most Max deep, counted as source:read_source_term/3 counts a term's
%   layout: every compound term is a level, and the elements of a list are one level below
%   it, however long the list. The check is iterative (it never recurses on the C stack),
%   and for all but large terms it is one term_size/2: a term D deep takes at least 2D
%   cells.
term_within_depth(Term, Max) :-
    term_size(Term, Cells),
    (   Cells =< 2 * Max
    ->  true
    ;   terms_within([Term-0], Max)
    ).

% terms_within(+Agenda, +Max): every Term-Depth of Agenda (Depth: the levels above Term)
% nests at most Max deep; a list's tail stays at the list's own depth.
terms_within([], _).
terms_within([T-D|Agenda0], Max) :-
    (   compound(T)
    ->  D1 is D + 1,
        D1 =< Max,
        (   T = [H|Tail]
        ->  Agenda = [H-D1, Tail-D|Agenda0]
        ;   compound_name_arguments(T, _, Args),
            foldl(push_at(D1), Args, Agenda0, Agenda)
        )
    ;   Agenda = Agenda0
    ),
    terms_within(Agenda, Max).

push_at(D, Arg, Agenda, [Arg-D|Agenda]).

%!  text_term(+Text:string, -Read) is det.
%
%   Read is what Text holds, read as term_string/2 reads it: term(Term) for a term that
%   nests at most max_term_depth/1 deep, deep(Brackets) for one that nests deeper (Brackets:
%   the opening brackets Text holds), or error(E) for a text that does not read. A text of
%   at most twice max_term_depth/1 characters cannot nest deeper and is read as it is (most
%   are); of longer ones, one with more opening brackets than max_text_brackets/1 is not read
%   at all, and one with more than max_term_depth/1 (which may still nest shallow: f(a(1),
%   a(2), ...)) is read in a thread whose C stack has room for them all.
text_term(Text, Read) :-
    string_length(Text, Length),
    max_term_depth(Max),
    Length =< 2 * Max,                      % a level takes two characters at least, f( or a,
    !,
    catch(term_string(Term, Text), E, true),
    (   var(E)
    ->  Read = term(Term)
    ;   Read = error(E)
    ).
text_term(Text, Read) :-
    split_string(Text, "([{", "", Parts),     % C code: no Prolog step per character
    length(Parts, N),
    Brackets is N - 1,
    max_term_depth(Max),
    max_text_brackets(MaxBrackets),
    (   Brackets =< Max
    ->  read_text(Text, Max, Read0)
    ;   Brackets > MaxBrackets
    ->  Read0 = deep
    ;   CStack is 16 * 1024 * 1024 + Brackets * 2048,  % a level takes some 600 bytes
        in_thread(read_text(Text, Max, Read0), Read0, CStack)
    ),
    (   Read0 == deep
    ->  Read = deep(Brackets)
    ;   Read = Read0
    ).

read_text(Text, Max, Read) :-
    catch(term_string(Term, Text), E, true),
    (   nonvar(E)
    ->  Read = error(E)
    ;   term_within_depth(Term, Max)
    ->  Read = term(Term)
    ;   Read = deep
    ).

%   max_text_brackets(-Max): a request's text with more opening brackets is refused unread.
max_text_brackets(100000).

%!  in_thread(:Goal, ?Template, +CStack:integer) is semidet.
%
%   Goal, run once in a thread of its own with a C stack of CStack bytes, binds Template (a
%   copy); its exception is raised here, and it fails here where it fails there.
in_thread(Goal, Template, CStack) :-
    message_queue_create(Queue),
    call_cleanup(( thread_create(thread_run(Queue, Goal, Template), Id,
                                 [c_stack(CStack), stack_limit(268435456)]),
                   thread_join(Id, _),
                   thread_get_message(Queue, Reply)
                 ),
                 message_queue_destroy(Queue)),
    (   Reply = ok(Template)
    ->  true
    ;   Reply = error(E)
    ->  throw(E)
    ;   fail
    ).

thread_run(Queue, Goal, Template) :-
    (   catch(Goal, E, true)
    ->  (   var(E)
        ->  Reply = ok(Template)
        ;   Reply = error(E)
        )
    ;   Reply = failed
    ),
    thread_send_message(Queue, Reply).

read_error(error(syntax_error(What), Context), Before, syntax(Line, Message)) :-
    !,
    (   (   Context = file(_, Line, LinePos, _)
        ;   Context = stream(_, Line, LinePos, _)
        )
    ->  Column is LinePos + 1
    ;   Line is Before + 1,
        Column = 0
    ),
    message_text(error(syntax_error(What), _), Text),
    (   Column > 0
    ->  format(string(Message), "~w (column ~d)", [Text, Column])
    ;   Message = Text
    ).
read_error(E, Before, failed(Line, Message)) :-
    Line is Before + 1,
    message_text(E, Text),
    format(string(Message), "the file cannot be read on from here: ~w", [Text]).

% layout_within(+Layout, +Max): the term whose subterm_positions are Layout nests at most
% Max deep. Every bracket and every compound term, an operator's included, is a level; the
% elements of a list are one level below it, however long the list.
layout_within(_, Max) :-
    Max < 0,
    !,
    fail.
layout_within(Layout, Max) :-
    Max1 is Max - 1,
    (   var(Layout)
    ->  true
    ;   Layout = term_position(_, _, _, _, Args)
    ->  layouts_within(Args, Max1)
    ;   Layout = list_position(_, _, Elems, Tail)
    ->  layouts_within(Elems, Max1),
        (   Tail == none
        ->  true
        ;   layout_within(Tail, Max1)
        )
    ;   Layout = brace_term_position(_, _, Arg)
    ->  layout_within(Arg, Max1)
    ;   Layout = parentheses_term_position(_, _, Content)
    ->  layout_within(Content, Max1)
    ;   Layout = dict_position(_, _, _, _, KVs)
    ->  layouts_within(KVs, Max1)
    ;   Layout = key_value_position(_, _, _, _, _, KeyLayout, ValueLayout)
    ->  layout_within(KeyLayout, Max),
        layout_within(ValueLayout, Max)
    ;   true                            % From-To, string_position/2: a leaf
    ).

layouts_within([], _).
layouts_within([L|Ls], Max) :-
    layout_within(L, Max),
    layouts_within(Ls, Max).

%!  source_names(+File, +Line:integer, ?Clause, -Names:list) is det.
%
%   Names are the variable names of the term that starts at Line of File, bound to the
%   variables of Clause where the term is a variant of it; [] where it is not (a clause the
%   compiler rewrote), or for a line with no term.
source_names(File, Line, Clause, Names) :-
    (   Line > 0,
        (   source_file_property(File, module(M))
        ->  true
        ;   M = user
        ),
        catch(setup_call_cleanup(open(File, read, In, [encoding(utf8)]),
                                 term_at(In, M, Line, Term, Names0),
                                 close(In)),
              _, fail),
        Term =@= Clause
    ->  Term = Clause,
        Names = Names0
    ;   Names = []
    ).

% term_at(+In, +Module, +Line, -Term, -Names): the term of In that starts at Line.
term_at(In, M, Line, Term, Names) :-
    read_source_term(In, M, Read),
    (   Read = term(L, T, Ns)
    ->  (   L == Line
        ->  Term = T,
            Names = Ns
        ;   L < Line
        ->  term_at(In, M, Line, Term, Names)
        )
    ;   Read \== end,
        Read \= failed(_, _)
    ->  term_at(In, M, Line, Term, Names)
    ).

%!  named_problems(+Found:list, -Problems:list) is det.
%
%   Problems are the problems of Found, in its order: each `found(Kind, File, Line, Clause,
%   Message)` of it becomes `problem(Kind, File, Line, Text)`, Text its Message (message_of/3)
%   written with the names File gives the variables of the clause that starts at Line, as
%   source_names/4 finds them; any other element is a problem already and stays. Each file
%   is read once, however many problems it has (source_names/4 reads it once per problem,
%   which made 10,000 of them take minutes).
named_problems(Found, Problems) :-
    findall(File, member(found(_, File, _, _, _), Found), Files0),
    sort(Files0, Files),
    foldl(add_source_index, Files, t, Indexes),
    maplist(named_problem(Indexes), Found, Problems).

add_source_index(File, Indexes0, Indexes) :-
    source_index(File, Index),
    put_assoc(File, Indexes0, Index, Indexes).

named_problem(Indexes, Found, Problem) :-
    (   Found = found(Kind, File, Line, Clause, Message)
    ->  get_assoc(File, Indexes, Index),
        (   get_assoc(Line, Index, term(Term, Names0)),
            Term =@= Clause
        ->  copy_term(Term-Names0, Clause-Names)
        ;   Names = []
        ),
        named_text(Names, Message, Text),
        Problem = problem(Kind, File, Line, Text)
    ;   Problem = Found
    ).

% source_index(+File, -Index): Index maps each line of File that starts a term to
% term(Term, VariableNames), the first term that starts there; empty for a file that
% cannot be read.
source_index(File, Index) :-
    (   atom(File),
        File \== '',
        (   source_file_property(File, module(M))
        ->  true
        ;   M = user
        ),
        catch(setup_call_cleanup(open(File, read, In, [encoding(utf8)]),
                                 source_terms(In, M, 0, Pairs),
                                 close(In)),
              _, fail)
    ->  list_to_assoc(Pairs, Index)
    ;   empty_assoc(Index)
    ).

% source_terms(+In, +Module, +Last, -Pairs): Line-term(Term, Names) for each term of In
% that starts on a line after Last, the first of a line only, in the order of the lines.
source_terms(In, M, Last, Pairs) :-
    read_source_term(In, M, Read),
    (   Read = term(Line, Term, Names)
    ->  (   Line > Last
        ->  Pairs = [Line-term(Term, Names)|Pairs1],
            source_terms(In, M, Line, Pairs1)
        ;   source_terms(In, M, Last, Pairs)
        )
    ;   Read == end
    ->  Pairs = []
    ;   Read = failed(_, _)
    ->  Pairs = []
    ;   source_terms(In, M, Last, Pairs)
    ).

%!  message_of(-Message, +Format, +Args:list) is det.
%
%   Message is the message about a clause that Format and Args write, as named_text/3 takes
%   it: formatted once its variables have the names the file gives them.
message_of(Format-Args, Format, Args).

%!  named_text(+Names:list, +Message, -Text:string) is det.
%
%   Text is Message, Format-Args or a string, with each variable of Args that Names
%   (read_term/2's variable_names) names written with that name, and any other as `_`: a
%   message shows `in_txi(P)` as the file wrote it, never `in_txi(_12345)`.
named_text(_, Text, Text) :-
    string(Text),
    !.
named_text(Names, Format-Args, Text) :-
    copy_term(Names-Args, Names1-Args1),
    maplist(name_variable, Names1),
    term_variables(Args1, Others),
    maplist(=('$VAR'('_')), Others),
    format(string(Text), Format, Args1).

name_variable(Name = Var) :-
    (   var(Var)
    ->  Var = '$VAR'(Name)
    ;   true
    ).

%!  message_text(+Message, -Text:string) is det.
%
%   Text is Message (an error term or any message term) as SWI-Prolog would print it; for
%   one nested deeper than max_term_depth/1, which printing would crash on (see above), a
%   line that says so.
message_text(E, Text) :-
    max_term_depth(Max),
    \+ term_within_depth(E, Max),
    !,
    (   E = error(Formal, _),
        nonvar(Formal)
    ->  functor(Formal, Name, Arity)
    ;   functor(E, Name, Arity)
    ),
    format(string(Text), "an error (~q) whose term nests deeper than ~D (brackets, \c
           arguments and operators): a rule of the domain file builds a term that deep",
           [Name/Arity, Max]).
message_text(E, Text) :-
    (   catch('$messages':translate_message(E, Lines, []), _, fail)
    ->  with_output_to(string(T0), print_message_lines(current_output, '', Lines)),
        split_string(T0, "", "\n ", [Text])
    ;   format(string(Text), "~q", [E])
    ).
