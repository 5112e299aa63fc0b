"""The text form of SpectRL: a hand-written parser and a printer that round-trips.

Specifications are written with the paper's words over named regions::

    achieve A; (achieve B or achieve C) ensuring !LAVA

Grammar (EBNF; ``NAME`` is ``[A-Za-z_][A-Za-z0-9_]*`` minus the reserved words)::

    spec      = seq_spec , { "or" , seq_spec } ;            (* left-associative *)
    seq_spec  = post_spec , { ";" , post_spec } ;           (* left-associative *)
    post_spec = primary , { "ensuring" , pred } ;           (* postfix, may repeat *)
    primary   = "achieve" , pred | "(" , spec , ")" ;
    pred      = conj , { "|" , conj } ;
    conj      = neg , { "&" , neg } ;
    neg       = { "!" } , pred_atom ;
    pred_atom = NAME | "true" | "false" | "(" , pred , ")" ;

Precedence, loosest first:

* specifications: ``or`` < ``;`` < ``ensuring``. ``ensuring`` is postfix and binds to the
  ``achieve ...`` or parenthesised specification right before it, so
  ``achieve A; achieve B ensuring C`` is ``achieve A; (achieve B ensuring C)``,
  ``a; b or c; d`` is ``(a; b) or (c; d)`` and ``achieve A ensuring B ensuring C`` is
  ``(achieve A ensuring B) ensuring C``. ``;`` and ``or`` are left-associative, like
  :func:`~autospec.specs.spec.seq` and :func:`~autospec.specs.spec.choose`.
* predicates: ``|`` (union) < ``&`` (intersection) < ``!`` (complement, prefix).
  The predicate after ``achieve`` / ``ensuring`` extends as far as ``&``, ``|`` allow, so
  ``achieve A | B ensuring !C & D`` is ``Ensuring(Achieve(A | B), ~C & D)``.

Lexical rules: whitespace and newlines separate tokens; ``#`` starts a comment that runs to
the end of the line. Reserved words: ``achieve``, ``ensuring``, ``or``, ``true``, ``false``
and (only to give a helpful message) ``and``, ``not``; a region with one of these names can
neither be referred to nor printed. Parentheses may nest at most :data:`MAX_NESTING` deep.

Names resolve through the ``regions`` mapping and each leaf becomes ``Named(name, region)``
(a mapping value that already is ``Named`` with the same name is used as is). Predicate
chains are built with :meth:`Intersection.of`, :meth:`Union.of` and :meth:`Complement.of`,
exactly like the Python operators ``&``, ``|``, ``~``: ``a & b & c`` and ``(a & b) & c``
both give one 3-part :class:`Intersection`, ``!!a`` gives ``a`` and ``a & true`` gives ``a``.

Round trip: :func:`to_text` prints minimal parentheses and
``parse(to_text(s), regions_of(s)) == s`` for every spec whose predicates are in that
normal form (anything built with ``&``, ``|``, ``~``, ``-``, the ``.of`` constructors or by
this parser). A predicate built by calling ``Intersection(...)`` / ``Union(...)`` /
``Complement(...)`` directly still prints to an equivalent text (same robustness
everywhere); it parses back to its normal form.

Every error is a :class:`~autospec.specs.errors.SpecError` carrying the 1-based ``line`` and
``column`` of the offending token (and ``source``, when given); its message shows the line
with a caret under that token.
"""

from __future__ import annotations

import difflib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass

from .errors import SpecError
from .regions import (EVERYTHING, NOTHING, Complement, Everything, Intersection, Named,
                      Nothing, Region, Union)
from .spec import Achieve, Choose, Ensuring, Seq, Spec

__all__ = ["parse", "parse_predicate", "to_text", "predicate_to_text", "regions_of",
           "KEYWORDS", "RESERVED_WORDS", "MAX_NESTING"]

KEYWORDS: frozenset[str] = frozenset({"achieve", "ensuring", "or", "true", "false"})
"""The words of the language."""

RESERVED_WORDS: frozenset[str] = KEYWORDS | {"and", "not"}
"""Words that cannot be region names in the text form (``and``/``not`` get a hint)."""

MAX_NESTING: int = 100
"""How deep parentheses may nest (keeps the recursive-descent parser off Python's limit)."""

_OPERATORS = frozenset(";()&|!")
_MAX_LISTED_NAMES = 30

# Hints for words and characters people write when they mean something else.
_WORD_HINTS: dict[str, str] = {
    "and": "use '&' to intersect predicates, or ';' to do one specification after another",
    "not": "use '!' for the complement of a predicate, e.g. 'ensuring !LAVA'",
    "reach": "SpectRL writes 'achieve <predicate>'",
    "eventually": "SpectRL writes 'achieve <predicate>'",
    "avoid": "SpectRL writes '<spec> ensuring !<predicate>'",
    "always": "SpectRL writes '<spec> ensuring <predicate>'",
    "then": "use ';' to do one specification after another",
    "True": "the literal is 'true' (lower case)",
    "False": "the literal is 'false' (lower case)",
}
_CHAR_HINTS: dict[str, str] = {
    "~": "use '!' for the complement of a predicate",
    "-": "to remove a region write 'A & !B'",
    ",": "use ';' to sequence specifications",
    "{": "group with '(' and ')'",
    "[": "group with '(' and ')'",
}


# ---------------------------------------------------------------------- tokens
@dataclass(frozen=True)
class _Token:
    """One token. ``kind`` is ``"name"``, ``"keyword"``, ``"op"`` or ``"eof"``."""

    kind: str
    text: str
    line: int
    column: int

    def describe(self) -> str:
        if self.kind == "eof":
            return "the end of input"
        if self.kind == "name":
            return f"region name {self.text!r}"
        if self.kind == "keyword":
            return f"keyword {self.text!r}"
        return f"{self.text!r}"


def _snippet(text: str, line: int, column: int) -> str:
    """The source line with a caret under ``column`` (windowed when the line is long)."""
    lines = text.split("\n")
    src = lines[line - 1] if 0 < line <= len(lines) else ""
    src = src.rstrip("\r").replace("\t", " ")
    if not src.strip():
        return ""
    caret = column - 1
    if len(src) > 80:
        start = max(0, caret - 40)
        prefix = "..." if start > 0 else ""
        src = prefix + src[start:start + 80] + ("..." if start + 80 < len(src) else "")
        caret = caret - start + len(prefix)
    return f"\n    {src}\n    {' ' * caret}^"


def _error(message: str, text: str, line: int, column: int, source: str | None) -> SpecError:
    return SpecError(message + _snippet(text, line, column), line=line, column=column,
                     source=source)


def _tokenize(text: str, source: str | None) -> list[_Token]:
    """Split ``text`` into tokens; the last one is ``eof``, placed right after the last token."""
    tokens: list[_Token] = []
    i, n, line, col = 0, len(text), 1, 1
    end_line, end_col = 1, 1
    while i < n:
        ch = text[i]
        if ch == "\n":
            i, line, col = i + 1, line + 1, 1
            continue
        if ch in " \t\r\f\v":
            i, col = i + 1, col + 1
            continue
        if ch == "#":
            j = text.find("\n", i)
            j = n if j < 0 else j
            col += j - i
            i = j
            continue
        if ch in _OPERATORS:
            if ch in "&|" and i + 1 < n and text[i + 1] == ch:
                raise _error(f"{ch * 2!r} is not an operator: write a single {ch!r}",
                             text, line, col, source)
            tokens.append(_Token("op", ch, line, col))
            i, col = i + 1, col + 1
            end_line, end_col = line, col
            continue
        if ch.isascii() and (ch.isalnum() or ch == "_"):
            j = i + 1
            while j < n and text[j].isascii() and (text[j].isalnum() or text[j] == "_"):
                j += 1
            word = text[i:j]
            if ch.isdigit():
                raise _error(f"unexpected {word!r}: a region name starts with a letter or '_'",
                             text, line, col, source)
            kind = "keyword" if word in RESERVED_WORDS else "name"
            tokens.append(_Token(kind, word, line, col))
            i, col = j, col + (j - i)
            end_line, end_col = line, col
            continue
        hint = _CHAR_HINTS.get(ch)
        raise _error(f"unexpected character {ch!r}" + (f": {hint}" if hint else
                     " (the text form uses names, ';', '(', ')', '&', '|', '!' and '#' comments)"),
                     text, line, col, source)
    tokens.append(_Token("eof", "", end_line, end_col))
    return tokens


# ---------------------------------------------------------------------- parser
class _Parser:
    """Recursive descent over the token list; one method per grammar rule."""

    def __init__(self, text: str, regions: Mapping[str, Region], source: str | None) -> None:
        if not isinstance(text, str):
            raise SpecError(f"expected the specification as a str, got {type(text).__name__}",
                            source=source)
        if not isinstance(regions, Mapping):
            raise SpecError(f"regions must be a mapping from names to Regions, got "
                            f"{type(regions).__name__}", source=source)
        self.text = text
        self.regions = regions
        self.source = source
        self.tokens = _tokenize(text, source)
        self.pos = 0
        self.depth = 0

    # ------------------------------------------------------------ helpers
    def peek(self) -> _Token:
        return self.tokens[self.pos]

    def advance(self) -> _Token:
        tok = self.tokens[self.pos]
        if tok.kind != "eof":
            self.pos += 1
        return tok

    def at(self, kind: str, text: str) -> bool:
        tok = self.tokens[self.pos]
        return tok.kind == kind and tok.text == text

    def error(self, message: str, tok: _Token) -> SpecError:
        return _error(message, self.text, tok.line, tok.column, self.source)

    def open_paren(self) -> _Token:
        tok = self.advance()
        self.depth += 1
        if self.depth > MAX_NESTING:
            raise self.error(f"parentheses nest more than {MAX_NESTING} deep", tok)
        return tok

    def close_paren(self, opened: _Token, expected: str) -> None:
        tok = self.peek()
        if self.at("op", ")"):
            self.advance()
            self.depth -= 1
            return
        if tok.kind == "eof":
            raise self.error("unclosed '(': the input ends before its matching ')'", opened)
        raise self.error(f"expected {expected} or ')' to close the '(' at line {opened.line}, "
                         f"column {opened.column}, but found {tok.describe()}"
                         + self.hint_for(tok), tok)

    def hint_for(self, tok: _Token) -> str:
        hint = _WORD_HINTS.get(tok.text) if tok.kind in ("name", "keyword") else None
        return f" ({hint})" if hint else ""

    def unknown_name_hint(self, name: str) -> str:
        known = [k for k in self.regions if isinstance(k, str)]
        if name in _WORD_HINTS:
            return f"; {_WORD_HINTS[name]}"
        if not known:
            return "; no regions are defined"
        exact_case = [k for k in known if k.lower() == name.lower()]
        close = exact_case or difflib.get_close_matches(name, known, n=1, cutoff=0.6)
        listed = sorted(known)
        more = ""
        if len(listed) > _MAX_LISTED_NAMES:
            more = f", ... ({len(listed) - _MAX_LISTED_NAMES} more)"
            listed = listed[:_MAX_LISTED_NAMES]
        msg = f"; did you mean {close[0]!r}?" if close else ""
        return msg + f" (known regions: {', '.join(listed)}{more})"

    # ------------------------------------------------------------ specifications
    def parse_spec_document(self) -> Spec:
        if self.peek().kind == "eof":
            raise self.error("empty specification: expected 'achieve <predicate>' or '('",
                             self.peek())
        spec = self.spec()
        tok = self.peek()
        if tok.kind != "eof":
            raise self.unexpected_after_spec(tok)
        return spec

    def unexpected_after_spec(self, tok: _Token) -> SpecError:
        if self.at("op", ")"):
            return self.error("unmatched ')': there is no '(' open here", tok)
        hint = self.hint_for(tok)
        if not hint and (tok.kind == "name" or self.at("keyword", "true")
                         or self.at("keyword", "false") or self.at("op", "!")):
            hint = " (combine predicates with '&' or '|')"
        elif not hint and (self.at("keyword", "achieve") or self.at("op", "(")):
            hint = " (a ';' or 'or' is missing before it)"
        return self.error(f"expected ';', 'or', 'ensuring' or the end of input, but found "
                          f"{tok.describe()}" + hint, tok)

    def spec(self) -> Spec:
        left = self.seq_spec(None)
        while self.at("keyword", "or"):
            self.advance()
            left = Choose(left, self.seq_spec("'or'"))
        return left

    def seq_spec(self, after: str | None) -> Spec:
        left = self.post_spec(after)
        while self.at("op", ";"):
            self.advance()
            left = Seq(left, self.post_spec("';'"))
        return left

    def post_spec(self, after: str | None) -> Spec:
        spec = self.primary(after)
        while self.at("keyword", "ensuring"):
            self.advance()
            spec = Ensuring(spec, self.pred("'ensuring'"))
        return spec

    def primary(self, after: str | None) -> Spec:
        tok = self.peek()
        if self.at("keyword", "achieve"):
            self.advance()
            return Achieve(self.pred("'achieve'"))
        if self.at("op", "("):
            opened = self.open_paren()
            if self.at("op", ")"):
                raise self.error("empty parentheses: expected a specification between '(' "
                                 "and ')'", self.peek())
            spec = self.spec()
            self.close_paren(opened, "';', 'or', 'ensuring'")
            return spec
        raise self.expected_spec(tok, after)

    def expected_spec(self, tok: _Token, after: str | None) -> SpecError:
        where = f" after {after}" if after else ""
        msg = f"expected a specification ('achieve <predicate>' or '('){where}, but found "
        msg += tok.describe()
        if tok.kind == "name":
            if tok.text in self.regions:
                msg += (f"; a region is a predicate, not a specification: did you mean "
                        f"'achieve {tok.text}'?")
                if after == "'or'":
                    msg += " (predicates combine with '|': 'achieve A | B')"
            else:
                msg += self.unknown_name_hint(tok.text)
        elif tok.kind == "keyword" and tok.text in ("true", "false"):
            msg += f"; {tok.text!r} is a predicate, not a specification"
        elif self.at("op", "!"):
            msg += ("; '!' starts a predicate: to stay out of a region write "
                    "'<spec> ensuring !<predicate>'")
        elif self.at("op", ")"):
            msg += "; a specification is missing before ')'"
        else:
            msg += self.hint_for(tok)
        return self.error(msg, tok)

    # ------------------------------------------------------------ predicates
    def parse_predicate_document(self) -> Region:
        if self.peek().kind == "eof":
            raise self.error("empty predicate: expected a region name, 'true', 'false', '!' "
                             "or '('", self.peek())
        region = self.pred(None)
        tok = self.peek()
        if tok.kind != "eof":
            if self.at("op", ")"):
                raise self.error("unmatched ')': there is no '(' open here", tok)
            raise self.error(f"expected '&', '|' or the end of the predicate, but found "
                             f"{tok.describe()}" + self.hint_for(tok), tok)
        return region

    def pred(self, after: str | None) -> Region:
        parts = [self.conj(after)]
        while self.at("op", "|"):
            self.advance()
            parts.append(self.conj("'|'"))
        return parts[0] if len(parts) == 1 else Union.of(*parts)

    def conj(self, after: str | None) -> Region:
        parts = [self.neg(after)]
        while self.at("op", "&"):
            self.advance()
            parts.append(self.neg("'&'"))
        return parts[0] if len(parts) == 1 else Intersection.of(*parts)

    def neg(self, after: str | None) -> Region:
        bangs = 0
        while self.at("op", "!"):
            self.advance()
            bangs += 1
        region = self.pred_atom("'!'" if bangs else after)
        for _ in range(bangs):
            region = Complement.of(region)
        return region

    def pred_atom(self, after: str | None) -> Region:
        tok = self.peek()
        if tok.kind == "name":
            self.advance()
            return self.lookup(tok)
        if self.at("keyword", "true"):
            self.advance()
            return EVERYTHING
        if self.at("keyword", "false"):
            self.advance()
            return NOTHING
        if self.at("op", "("):
            opened = self.open_paren()
            if self.at("op", ")"):
                raise self.error("empty parentheses: expected a predicate between '(' and ')'",
                                 self.peek())
            region = self.pred(None)
            self.close_paren(opened, "'&', '|'")
            return region
        where = f" after {after}" if after else ""
        msg = (f"expected a predicate (a region name, 'true', 'false', '!' or '('){where}, "
               f"but found {tok.describe()}")
        if tok.kind == "keyword" and tok.text in ("achieve", "ensuring", "or"):
            msg += (f"; {tok.text!r} belongs to specifications, predicates combine regions "
                    f"with '&', '|' and '!'")
        else:
            msg += self.hint_for(tok)
        raise self.error(msg, tok)

    def lookup(self, tok: _Token) -> Region:
        name = tok.text
        if name not in self.regions:
            raise self.error(f"unknown region {name!r}" + self.unknown_name_hint(name), tok)
        value = self.regions[name]
        if not isinstance(value, Region):
            raise self.error(f"regions[{name!r}] is a {type(value).__name__}, not a Region", tok)
        if isinstance(value, Named) and value.name == name:
            return value
        return Named(name, value)


def _run(parser_method_name: str, text: str, regions: Mapping[str, Region],
         source: str | None) -> object:
    parser = _Parser(text, regions, source)
    try:
        return getattr(parser, parser_method_name)()
    except RecursionError:  # pragma: no cover - MAX_NESTING keeps us well below the limit
        raise SpecError("specification nested too deeply to parse", source=source) from None


def parse(text: str, regions: Mapping[str, Region], *, source: str | None = None) -> Spec:
    """Parse the text form of a SpectRL specification.

    :param text: the specification, e.g. ``"achieve A; (achieve B or achieve C) ensuring !L"``;
        may span lines and contain ``#`` comments.
    :param regions: the regions the text may name; each leaf becomes ``Named(name, region)``.
    :param source: where the text came from (a file name), shown in error messages.
    :returns: the :class:`~autospec.specs.spec.Spec` AST.
    :raises SpecError: on any syntax error or unknown name, with ``line`` and ``column``.
    """
    spec = _run("parse_spec_document", text, regions, source)
    assert isinstance(spec, Spec)
    return spec


def parse_predicate(text: str, regions: Mapping[str, Region], *,
                    source: str | None = None) -> Region:
    """Parse a predicate alone (``"A & !(B | C)"``) into a :class:`Region`.

    :param text: the predicate text.
    :param regions: the regions the text may name.
    :param source: where the text came from, shown in error messages.
    :raises SpecError: on any syntax error or unknown name, with ``line`` and ``column``.
    """
    region = _run("parse_predicate_document", text, regions, source)
    assert isinstance(region, Region)
    return region


# ---------------------------------------------------------------------- printer
_P_OR, _P_AND, _P_NOT = 0, 1, 2          # predicate levels, loosest first
_S_OR, _S_SEQ, _S_ENS, _S_ATOM = 0, 1, 2, 3  # specification levels, loosest first


def predicate_to_text(region: Region) -> str:
    """Print a predicate: names, ``true``, ``false``, ``&``, ``|``, ``!``, minimal parentheses.

    :raises SpecError: for a region without a name (a bare ``Box`` etc.) or a ``Named`` whose
        name is a reserved word.
    """
    return _pred_text(region, _P_OR)


def _pred_text(region: Region, min_level: int) -> str:
    if isinstance(region, Named):
        if region.name in RESERVED_WORDS:
            raise SpecError(f"region name {region.name!r} is a reserved word of the text form; "
                            f"rename the region")
        return region.name
    if isinstance(region, Everything):
        return "true"
    if isinstance(region, Nothing):
        return "false"
    if isinstance(region, Complement):
        return "!" + _pred_text(region.inner, _P_NOT)
    if isinstance(region, (Intersection, Union)):
        conj = isinstance(region, Intersection)
        if not region.parts:
            return "true" if conj else "false"
        if len(region.parts) == 1:
            return _pred_text(region.parts[0], min_level)
        level = _P_AND if conj else _P_OR
        text = (" & " if conj else " | ").join(_pred_text(p, level) for p in region.parts)
        return f"({text})" if level < min_level else text
    raise SpecError(f"cannot print the anonymous region {region.describe()}: the text form "
                    f"refers to regions by name; give it one with region.named('NAME')")


def to_text(spec: Spec) -> str:
    """Print a specification in the text form with minimal parentheses.

    ``parse(to_text(s), regions_of(s)) == s`` for specs whose predicates are in normal form
    (see the module docstring).

    :raises SpecError: when a predicate cannot be printed (an anonymous region).
    """
    if not isinstance(spec, Spec):
        raise SpecError(f"to_text needs a Spec, got {type(spec).__name__}")
    return _spec_text(spec, _S_OR)


def _spec_text(spec: Spec, min_level: int) -> str:
    if isinstance(spec, Achieve):
        text, level = "achieve " + predicate_to_text(spec.target), _S_ATOM
    elif isinstance(spec, Ensuring):
        constraints: list[Region] = []
        inner: Spec = spec
        while isinstance(inner, Ensuring):
            constraints.append(inner.constraint)
            inner = inner.spec
        text = _spec_text(inner, _S_ATOM) + "".join(
            " ensuring " + predicate_to_text(c) for c in reversed(constraints))
        level = _S_ENS
    elif isinstance(spec, Seq):
        rights: list[Spec] = []
        inner = spec
        while isinstance(inner, Seq):
            rights.append(inner.second)
            inner = inner.first
        text = "; ".join([_spec_text(inner, _S_ENS)]
                         + [_spec_text(r, _S_ENS) for r in reversed(rights)])
        level = _S_SEQ
    elif isinstance(spec, Choose):
        rights = []
        inner = spec
        while isinstance(inner, Choose):
            rights.append(inner.right)
            inner = inner.left
        text = " or ".join([_spec_text(inner, _S_SEQ)]
                           + [_spec_text(r, _S_SEQ) for r in reversed(rights)])
        level = _S_OR
    else:
        raise SpecError(f"cannot print a {type(spec).__name__}: not a SpectRL node")
    return f"({text})" if level < min_level else text


# ---------------------------------------------------------------------- names
def _named_leaves(region: Region) -> Iterator[Named]:
    """The outermost :class:`Named` regions of a predicate (names inside them are hidden)."""
    stack = [region]
    while stack:
        r = stack.pop()
        if isinstance(r, Named):
            yield r
        elif isinstance(r, (Intersection, Union)):
            stack.extend(reversed(r.parts))
        elif isinstance(r, Complement):
            stack.append(r.inner)


def regions_of(spec: Spec) -> dict[str, Region]:
    """The named regions a spec's text mentions: ``name -> Named`` in order of first use.

    Only the outermost names count (the text of ``Named("L", A | B)`` is just ``L``).

    :raises SpecError: if one name stands for two different regions.
    """
    if not isinstance(spec, Spec):
        raise SpecError(f"regions_of needs a Spec, got {type(spec).__name__}")
    out: dict[str, Region] = {}
    for predicate in spec.predicates():
        for leaf in _named_leaves(predicate):
            seen = out.setdefault(leaf.name, leaf)
            if seen != leaf:
                assert isinstance(seen, Named)
                raise SpecError(f"region name {leaf.name!r} stands for two different regions: "
                                f"{seen.region.describe()} and {leaf.region.describe()}")
    return out
