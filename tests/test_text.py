"""The text form of SpectRL: parser, printer, round trip and error messages."""

from __future__ import annotations

import operator

import pytest
import torch
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from autospec.specs.errors import SpecError
from autospec.specs.regions import (EVERYTHING, NOTHING, Ball, Box, Complement, Intersection,
                                    Named, Region, Union)
from autospec.specs.spec import Achieve, Choose, Ensuring, Seq, Spec, alw, choose, ev, seq
from autospec.specs.text import (MAX_NESTING, parse, parse_predicate, predicate_to_text,
                                 regions_of, to_text)

A = Box((0.0, 0.0), (1.0, 1.0)).named("A")
B = Box((1.0, 0.0), (2.0, 1.0)).named("B")
C = Box((0.0, 1.0), (1.0, 2.0)).named("C")
D = Box((0.5, 0.5), (1.5, 1.5)).named("D")
LAVA = Named("LAVA", Box((2.0, 2.0), (3.0, 3.0)) | Ball((0.0, 3.0), 0.5))
# A named composite whose inner names are hidden from the text form.
HOT = Named("HOT", A | Named("inner_only", Box((5.0, 5.0), (6.0, 6.0))))
REGIONS: dict[str, Region] = {r.name: r for r in (A, B, C, D, LAVA, HOT)}


def p(text: str) -> Spec:
    return parse(text, REGIONS)


def error_of(text: str, *, predicate: bool = False, source: str | None = None) -> SpecError:
    with pytest.raises(SpecError) as info:
        (parse_predicate if predicate else parse)(text, REGIONS, source=source)
    return info.value


# ---------------------------------------------------------------------- examples
def test_paper_example() -> None:
    spec = p("achieve A; (achieve B or achieve C) ensuring !LAVA")
    assert spec == Seq(Achieve(A), Ensuring(Choose(Achieve(B), Achieve(C)), ~LAVA))
    assert to_text(spec) == "achieve A; (achieve B or achieve C) ensuring !LAVA"


@pytest.mark.parametrize("text, expected", [
    ("achieve A; achieve B or achieve C; achieve D",
     choose(seq(ev(A), ev(B)), seq(ev(C), ev(D)))),
    ("achieve A; achieve B ensuring C", seq(ev(A), alw(ev(B), C))),
    ("achieve A ensuring B ensuring C", alw(alw(ev(A), B), C)),
    ("achieve A; achieve B; achieve C", Seq(Seq(ev(A), ev(B)), ev(C))),
    ("achieve A or achieve B or achieve C", Choose(Choose(ev(A), ev(B)), ev(C))),
    ("achieve A; (achieve B; achieve C)", Seq(ev(A), Seq(ev(B), ev(C)))),
    ("achieve A or (achieve B or achieve C)", Choose(ev(A), Choose(ev(B), ev(C)))),
    ("(achieve A; achieve B) ensuring C", alw(seq(ev(A), ev(B)), C)),
    ("achieve A ensuring B or achieve C", choose(alw(ev(A), B), ev(C))),
    ("achieve A | B & !C ensuring !D & A", alw(ev(A | (B & ~C)), ~D & A)),
    ("achieve (A | B) & C", ev((A | B) & C)),
    ("achieve true ensuring false", alw(ev(EVERYTHING), NOTHING)),
    ("((achieve A))", ev(A)),
])
def test_precedence_and_associativity(text: str, expected: Spec) -> None:
    assert p(text) == expected


def test_multiline_and_comments() -> None:
    text = """
    # go to A first
    achieve A;   # then
        (achieve B  # either B
         or achieve C)
    ensuring !LAVA  # never touch lava
    """
    assert p(text) == p("achieve A; (achieve B or achieve C) ensuring !LAVA")
    assert p("achieve A#comment without newline") == ev(A)
    assert p("achieve\tA\r\n;\r\nachieve B") == seq(ev(A), ev(B))


def test_predicate_chains_are_flattened_like_the_operators() -> None:
    abc = parse_predicate("A & B & C", REGIONS)
    assert isinstance(abc, Intersection) and abc.parts == (A, B, C)
    assert abc == A & B & C
    assert parse_predicate("(A & B) & C", REGIONS) == abc
    assert parse_predicate("A & (B & C)", REGIONS) == abc
    u = parse_predicate("A | B | C", REGIONS)
    assert isinstance(u, Union) and u.parts == (A, B, C)
    assert parse_predicate("!!A", REGIONS) == A
    assert parse_predicate("!A", REGIONS) == Complement(A)
    assert parse_predicate("A & true", REGIONS) == A
    assert parse_predicate("A | false", REGIONS) == A
    assert parse_predicate("A & A", REGIONS) == A
    assert parse_predicate("!true", REGIONS) is NOTHING
    assert parse_predicate("true", REGIONS) is EVERYTHING
    assert parse_predicate("!A & B | C", REGIONS) == ((~A) & B) | C
    assert parse_predicate("!(A & B)", REGIONS) == ~(A & B)
    # '!' is applied iteratively: no recursion for long runs.
    assert parse_predicate("!" * 5001 + "A", REGIONS) == ~A


def test_names_resolve_to_named_regions() -> None:
    box = Box((0.0,), (1.0,))
    regions = {"X": box, "Y": Named("Y", box), "Z": Named("other", box)}
    assert parse_predicate("X", regions) == Named("X", box)
    assert parse_predicate("Y", regions) is regions["Y"]
    assert parse_predicate("Z", regions) == Named("Z", Named("other", box))


def test_source_is_reported() -> None:
    err = error_of("achieve Q", source="scenario.toml")
    assert err.source == "scenario.toml"
    assert str(err).startswith("scenario.toml:1:9: unknown region 'Q'")


# ---------------------------------------------------------------------- printer
@pytest.mark.parametrize("spec, text", [
    (ev(A), "achieve A"),
    (Seq(Seq(ev(A), ev(B)), ev(C)), "achieve A; achieve B; achieve C"),
    (Seq(ev(A), Seq(ev(B), ev(C))), "achieve A; (achieve B; achieve C)"),
    (Choose(ev(A), Choose(ev(B), ev(C))), "achieve A or (achieve B or achieve C)"),
    (Choose(Seq(ev(A), ev(B)), Seq(ev(C), ev(D))), "achieve A; achieve B or achieve C; achieve D"),
    (Seq(Choose(ev(A), ev(B)), ev(C)), "(achieve A or achieve B); achieve C"),
    (Seq(ev(A), Choose(ev(B), ev(C))), "achieve A; (achieve B or achieve C)"),
    (alw(Choose(ev(A), ev(B)), C), "(achieve A or achieve B) ensuring C"),
    (alw(Seq(ev(A), ev(B)), C), "(achieve A; achieve B) ensuring C"),
    (alw(alw(ev(A), B), C), "achieve A ensuring B ensuring C"),
    (Seq(alw(ev(A), B), ev(C)), "achieve A ensuring B; achieve C"),
    (ev(HOT), "achieve HOT"),
    (alw(ev(A | B), ~(C & D)), "achieve A | B ensuring !(C & D)"),
])
def test_printer_uses_minimal_parentheses(spec: Spec, text: str) -> None:
    assert to_text(spec) == text
    assert str(spec) == text
    assert parse(text, regions_of(spec)) == spec


@pytest.mark.parametrize("region, text", [
    (A & B & C, "A & B & C"),
    ((A | B) & C, "(A | B) & C"),
    (A | (B & C), "A | B & C"),
    (~(A | B), "!(A | B)"),
    (~A & B, "!A & B"),
    (EVERYTHING, "true"),
    (NOTHING, "false"),
    (Complement(Complement(A)), "!!A"),
    (Intersection((A,)), "A"),
    (Intersection(()), "true"),
    (Union(()), "false"),
    (Intersection((Union((A,)), B)), "A & B"),
    (Intersection((Union((A, C)),)), "A | C"),
    (Complement(Intersection((Union((A, C)),))), "!(A | C)"),
    (Intersection((Intersection((A, B)), C)), "A & B & C"),
])
def test_predicate_printer(region: Region, text: str) -> None:
    assert predicate_to_text(region) == text


def test_anonymous_region_cannot_be_printed() -> None:
    with pytest.raises(SpecError, match=r"anonymous region Box.*named\('NAME'\)"):
        predicate_to_text(A & Box((0.0,), (1.0,)))
    spec = ev(Box((0.0,), (1.0,)))
    with pytest.raises(SpecError, match="anonymous"):
        to_text(spec)
    assert str(spec) == repr(spec)  # Spec.__str__ falls back to repr


def test_reserved_names_cannot_be_printed() -> None:
    with pytest.raises(SpecError, match="reserved word"):
        to_text(ev(Box((0.0,), (1.0,)).named("or")))
    with pytest.raises(SpecError, match="reserved word"):
        predicate_to_text(Box((0.0,), (1.0,)).named("not"))


def test_printer_rejects_non_specs() -> None:
    with pytest.raises(SpecError, match="needs a Spec"):
        to_text(A)  # type: ignore[arg-type]

    class Weird(Spec):
        pass

    with pytest.raises(SpecError, match="not a SpectRL node"):
        to_text(Weird())


def test_long_chains_print_without_recursion() -> None:
    text = "; ".join(["achieve A"] * 2000)
    assert to_text(p(text)) == text
    text = " or ".join(["achieve A ensuring B"] * 2000)
    assert to_text(p(text)) == text


# ---------------------------------------------------------------------- regions_of
def test_regions_of() -> None:
    spec = p("achieve B; (achieve A or achieve HOT) ensuring !LAVA & B")
    names = regions_of(spec)
    assert list(names) == ["B", "A", "HOT", "LAVA"]
    assert names["HOT"] is HOT
    assert "inner_only" not in names
    assert regions_of(alw(ev(EVERYTHING), Box((0.0,), (1.0,)))) == {}


def test_regions_of_rejects_two_regions_with_one_name() -> None:
    other_a = Box((7.0, 7.0), (8.0, 8.0)).named("A")
    with pytest.raises(SpecError, match="'A' stands for two different regions"):
        regions_of(seq(ev(A), ev(other_a)))
    with pytest.raises(SpecError, match="needs a Spec"):
        regions_of("achieve A")  # type: ignore[arg-type]


# ---------------------------------------------------------------------- errors
@pytest.mark.parametrize("text, line, column, message", [
    ("", 1, 1, "empty specification"),
    ("  # only a comment\n\n", 1, 1, "empty specification"),
    ("achieve", 1, 8, ("expected a predicate (a region name, 'true', 'false', '!' or '(') "
                       "after 'achieve', but found the end of input")),
    ("achieve A;", 1, 11, "expected a specification ('achieve <predicate>' or '(') after ';'"),
    ("achieve A or", 1, 13, "after 'or', but found the end of input"),
    ("achieve A ensuring", 1, 19, "after 'ensuring', but found the end of input"),
    ("achieve A ensuring;", 1, 19, "after 'ensuring', but found ';'"),
    ("achieve Q", 1, 9, "unknown region 'Q' (known regions: A, B, C, D, HOT, LAVA)"),
    ("achieve A;\n  achieve Bx", 2, 11, "unknown region 'Bx'; did you mean 'B'?"),
    ("achieve lava", 1, 9, "did you mean 'LAVA'?"),
    ("achieve A &\n\n   !Q", 3, 5, "unknown region 'Q'"),
    ("(achieve A", 1, 1, "unclosed '('"),
    ("achieve A; ((achieve B)", 1, 12, "unclosed '('"),
    ("achieve (A | B", 1, 9, "unclosed '('"),
    ("achieve A)", 1, 10, "unmatched ')'"),
    ("(achieve A))", 1, 12, "unmatched ')'"),
    ("(achieve A achieve B)", 1, 12, ("expected ';', 'or', 'ensuring' or ')' to close the '(' at "
                                      "line 1, column 1, but found keyword 'achieve'")),
    ("achieve (A B)", 1, 12, "expected '&', '|' or ')' to close the '(' at line 1, column 9"),
    ("()", 1, 2, "empty parentheses: expected a specification"),
    ("achieve ()", 1, 10, "empty parentheses: expected a predicate"),
    ("A; achieve B", 1, 1, ("found region name 'A'; a region is a predicate, not a "
                            "specification: did you mean 'achieve A'?")),
    ("achieve A or B", 1, 14, "did you mean 'achieve B'? (predicates combine with '|'"),
    ("achieve A; (B | C)", 1, 13, "found region name 'B'; a region is a predicate"),
    ("true", 1, 1, "'true' is a predicate, not a specification"),
    ("achieve A;\n!B", 2, 1, ("'!' starts a predicate: to stay out of a region write "
                              "'<spec> ensuring !<predicate>'")),
    ("Q", 1, 1, "found region name 'Q' (known regions:"),
    ("reach A", 1, 1, "SpectRL writes 'achieve <predicate>'"),
    ("achieve A avoid B", 1, 11, ("expected ';', 'or', 'ensuring' or the end of input, but found "
                                  "region name 'avoid' (SpectRL writes '<spec> ensuring")),
    ("achieve A B", 1, 11, "(combine predicates with '&' or '|')"),
    ("achieve A achieve B", 1, 11, "(a ';' or 'or' is missing before it)"),
    ("achieve A and B", 1, 11, "keyword 'and' (use '&' to intersect predicates"),
    ("achieve not A", 1, 9, "keyword 'not' (use '!' for the complement"),
    ("achieve achieve A", 1, 9, "'achieve' belongs to specifications"),
    ("achieve A ensuring or", 1, 20, "'or' belongs to specifications"),
    ("achieve A; )", 1, 12, "a specification is missing before ')'"),
    ("achieve A ~ B", 1, 11, "unexpected character '~': use '!'"),
    ("achieve A && B", 1, 11, "'&&' is not an operator: write a single '&'"),
    ("achieve A || B", 1, 11, "'||' is not an operator: write a single '|'"),
    ("achieve A - B", 1, 11, "to remove a region write 'A & !B'"),
    ("achieve A\n\tachieve é", 2, 10, "unexpected character 'é'"),
    ("achieve 9rooms", 1, 9, "unexpected '9rooms': a region name starts with a letter"),
    ("achieve True", 1, 9, "the literal is 'true' (lower case)"),
    ("achieve A ensuring !", 1, 21, "after '!', but found the end of input"),
])
def test_error_positions_and_messages(text: str, line: int, column: int, message: str) -> None:
    err = error_of(text)
    assert (err.line, err.column) == (line, column), str(err)
    assert message in err.message, err.message
    assert str(err).startswith(f"{line}:{column}: ")


def test_error_message_shows_the_line_with_a_caret() -> None:
    err = error_of("achieve A;\n  achieve Bx # comment")
    assert err.message.endswith("\n      achieve Bx # comment\n              ^")


def test_error_snippet_of_a_long_line_is_windowed() -> None:
    text = "; ".join(["achieve A"] * 30) + "; achieve Q; " + "; ".join(["achieve B"] * 30)
    err = error_of(text)
    src, caret = err.message.split("\n")[1:]
    assert len(src) < 100 and src.strip().startswith("...") and src.endswith("...")
    assert src[caret.index("^"):].startswith("Q;")


@pytest.mark.parametrize("text, line, column, message", [
    ("", 1, 1, "empty predicate"),
    ("A &", 1, 4, "after '&', but found the end of input"),
    ("A | | B", 1, 5, "after '|', but found '|'"),
    ("A B", 1, 3, "expected '&', '|' or the end of the predicate, but found region name 'B'"),
    ("A)", 1, 2, "unmatched ')'"),
    ("(A", 1, 1, "unclosed '('"),
    ("achieve A", 1, 1, "'achieve' belongs to specifications"),
    ("A and B", 1, 3, "keyword 'and' (use '&'"),
    ("A ensuring B", 1, 3, "found keyword 'ensuring'"),
])
def test_predicate_errors(text: str, line: int, column: int, message: str) -> None:
    err = error_of(text, predicate=True)
    assert (err.line, err.column) == (line, column), str(err)
    assert message in err.message, err.message


def test_bad_arguments() -> None:
    with pytest.raises(SpecError, match="as a str, got int"):
        parse(42, REGIONS)  # type: ignore[arg-type]
    with pytest.raises(SpecError, match="must be a mapping"):
        parse("achieve A", [A])  # type: ignore[arg-type]
    with pytest.raises(SpecError, match=r"regions\['X'\] is a int, not a Region") as info:
        parse("achieve A; achieve X", {"A": A, "X": 3})  # type: ignore[dict-item]
    assert (info.value.line, info.value.column) == (1, 20)
    with pytest.raises(SpecError, match="no regions are defined"):
        parse("achieve A", {})


def test_many_known_names_are_truncated() -> None:
    regions = {f"R{i:03d}": Box((float(i),), (i + 1.0,)) for i in range(100)}
    err = error_of_regions("achieve Q", regions)
    assert "R000, R001" in err.message and "(70 more)" in err.message


def error_of_regions(text: str, regions: dict[str, Region]) -> SpecError:
    with pytest.raises(SpecError) as info:
        parse(text, regions)
    return info.value


def test_nesting_limit() -> None:
    ok = "(" * MAX_NESTING + "achieve A" + ")" * MAX_NESTING
    assert p(ok) == ev(A)
    assert p("achieve " + "(" * MAX_NESTING + "A" + ")" * MAX_NESTING) == ev(A)
    deep = "(" * (MAX_NESTING + 50) + "achieve A" + ")" * (MAX_NESTING + 50)
    err = error_of(deep)
    assert (err.line, err.column) == (1, MAX_NESTING + 1)
    assert f"nest more than {MAX_NESTING} deep" in err.message
    err = error_of("achieve " + "(" * 5000 + "A")
    assert "nest more than" in err.message


# ---------------------------------------------------------------------- properties
NAMED = [A, B, C, D, LAVA, HOT]
leaf_predicates = st.sampled_from([*NAMED, EVERYTHING, NOTHING])

normal_predicates = st.recursive(
    leaf_predicates,
    lambda sub: st.one_of(st.builds(operator.and_, sub, sub), st.builds(operator.or_, sub, sub),
                          st.builds(operator.invert, sub), st.builds(operator.sub, sub, sub)),
    max_leaves=8)

raw_predicates = st.recursive(
    leaf_predicates,
    lambda sub: st.one_of(
        st.lists(sub, min_size=1, max_size=3).map(lambda ps: Intersection(tuple(ps))),
        st.lists(sub, min_size=1, max_size=3).map(lambda ps: Union(tuple(ps))),
        st.builds(Complement, sub)),
    max_leaves=8)


def spec_strategy(predicates: st.SearchStrategy[Region]) -> st.SearchStrategy[Spec]:
    return st.recursive(
        st.builds(Achieve, predicates),
        lambda sub: st.one_of(st.builds(Ensuring, sub, predicates), st.builds(Seq, sub, sub),
                              st.builds(Choose, sub, sub)),
        max_leaves=10)


@settings(max_examples=300, deadline=None)
@given(spec_strategy(normal_predicates))
def test_round_trip(spec: Spec) -> None:
    text = to_text(spec)
    again = parse(text, regions_of(spec))
    assert again == spec, text
    assert to_text(again) == text


@settings(max_examples=200, deadline=None)
@given(normal_predicates)
def test_predicate_round_trip(region: Region) -> None:
    text = predicate_to_text(region)
    names = regions_of(ev(region))
    assert parse_predicate(text, names) == region, text


POINTS = torch.rand(256, 2, generator=torch.Generator().manual_seed(0)) * 4.0 - 0.5


@settings(max_examples=200, deadline=None)
@given(raw_predicates)
def test_printing_preserves_meaning_of_any_structure(region: Region) -> None:
    """Directly constructed (non-normal) predicates print to text with the same robustness."""
    text = predicate_to_text(region)
    again = parse_predicate(text, regions_of(ev(region)))
    assert torch.equal(again.robustness(POINTS), region.robustness(POINTS)), text


TOKEN_ALPHABET = ["achieve", "ensuring", "or", "true", "false", "and", "not", "A", "B", "Q",
                  "LAVA", ";", "(", ")", "&", "|", "!", "#", " ", "\n", "\t", "~", "9", "é",
                                 "&&", "reach"]
garbage = st.one_of(
    st.lists(st.sampled_from(TOKEN_ALPHABET), max_size=40).map(" ".join),
    st.lists(st.sampled_from(TOKEN_ALPHABET), max_size=40).map("".join),
    st.text(alphabet="achieveonsurgtfl ABQ;()&|!#\n~9_", max_size=80),
    st.text(max_size=40),
)


def _check_error_position(err: SpecError, text: str) -> None:
    lines = text.split("\n")
    assert err.line is not None and err.column is not None
    assert 1 <= err.line <= len(lines)
    assert 1 <= err.column <= len(lines[err.line - 1]) + 1


@settings(max_examples=600, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(garbage)
def test_parser_only_raises_spec_error(text: str) -> None:
    try:
        spec = p(text)
    except SpecError as err:
        _check_error_position(err, text)
    else:  # whatever parses, prints back to an equal spec
        assert parse(to_text(spec), REGIONS) == spec
    try:
        region = parse_predicate(text, REGIONS)
    except SpecError as err:
        _check_error_position(err, text)
    else:
        assert parse_predicate(predicate_to_text(region), REGIONS) == region
