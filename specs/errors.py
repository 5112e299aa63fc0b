"""The one error type of the specification layer."""

from __future__ import annotations


class SpecError(ValueError):
    """A specification, region or graph is malformed.

    The message says what is wrong and where: a source position (``line``, ``column``)
    for text, a key path for data, or the region/vertex/edge involved.
    """

    def __init__(self, message: str, *, line: int | None = None, column: int | None = None,
                 source: str | None = None) -> None:
        self.line = line
        self.column = column
        self.source = source
        where = ""
        if source is not None:
            where += f"{source}:"
        if line is not None:
            where += f"{line}:{column}: " if column is not None else f"{line}: "
        elif where:
            where += " "
        super().__init__(where + message)
        self.message = message
