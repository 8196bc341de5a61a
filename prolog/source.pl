:- module(source,
          [ read_source_term/3,         % +In, +Module, -Read
            max_term_depth/1,           % -Max
            source_names/4,             % +File, +Line, ?Clause, -Names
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
gave its variables (source_names/4, named_text/3): `in_txi(P)`, never `in_txi(_12345)`.
*/

:- use_module(library(apply)).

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
        catch(setup_call_cleanup(open(File, read, In),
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
%   Text is Message (an error term or any message term) as SWI-Prolog would print it.
message_text(E, Text) :-
    (   catch('$messages':translate_message(E, Lines, []), _, fail)
    ->  with_output_to(string(T0), print_message_lines(current_output, '', Lines)),
        split_string(T0, "", "\n ", [Text])
    ;   format(string(Text), "~q", [E])
    ).
