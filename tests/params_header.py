"""A pipeline's parameter header (kernels/<pipeline>/params.h) read back for the tests that hold
it to the Python parameter table (tests/tracking/test_params.py, tests/mapping/test_codes_params.py).

The header's conventions: each define has ``#ifndef X / #define X default / #endif``; each check
is ``#if <condition>`` followed by ``#error "<message>"``, the condition either a chain
``X != a && X != b ...`` or a range ``X < lo || X > hi`` (optionally ``|| X % m != 0``); the head
comment holds a table ``* | X | default | allowed | meaning |``.
"""
from __future__ import annotations

import re
from pathlib import Path


class ParamsHeader:
    def __init__(self, path: Path, prefix: str):
        self.path = path
        self.prefix = prefix  # "TRACK_" or "MAP_"

    def text(self) -> str:
        return self.path.read_text().replace("\\\n", " ")  # join continued preprocessor lines

    def defaults(self) -> dict[str, int]:
        pattern = rf"#ifndef ({self.prefix}\w+)\s*\n#define \1 (-?\d+)\s*\n#endif"
        return {m[1]: int(m[2]) for m in re.finditer(pattern, self.text())}

    def checks(self) -> list[tuple[str, str]]:
        """(condition, #error message) of every check."""
        return re.findall(r"#if ([^\n]*)\n#error \"([^\"]*)\"", self.text())

    def allowed(self) -> dict[str, set[int]]:
        """The values each define's check lets through."""
        p = self.prefix
        allowed: dict[str, set[int]] = {}
        for cond, _ in self.checks():
            cond = re.sub(r"\s+", " ", cond.strip())
            clauses = [c.strip() for c in re.split(r"&&|\|\|", cond)]
            ne = [re.fullmatch(rf"({p}\w+) != (\d+)", c) for c in clauses]
            if all(ne) and len({m[1] for m in ne}) == 1:
                allowed[ne[0][1]] = {int(m[2]) for m in ne}
                continue
            rng = re.fullmatch(rf"({p}\w+) < (\d+) \|\| \1 > (\d+)(?: \|\| \1 % (\d+) != 0)?", cond)
            if rng:
                step = int(rng[4]) if rng[4] else 1
                allowed[rng[1]] = {v for v in range(int(rng[2]), int(rng[3]) + 1) if v % step == 0}
        return allowed

    def table(self) -> dict[str, tuple[str, str]]:
        """name -> (default, allowed) columns of the table in the head comment."""
        rows = re.findall(rf"\* \| ({self.prefix}\w+)\s*\| ([^|]*)\| ([^|]*)\|", self.path.read_text())
        return {name: (default.strip(), allowed.strip()) for name, default, allowed in rows}


def _defines(table):
    return [p for p in table if p.kind == "define"]


def assert_same_names(header: ParamsHeader, table) -> None:
    names = {p.name for p in _defines(table)}
    assert set(header.defaults()) == names
    assert set(header.allowed()) == names
    assert set(header.table()) == names


def assert_same_defaults(header: ParamsHeader, table) -> None:
    defaults, comment = header.defaults(), header.table()
    for p in _defines(table):
        assert defaults[p.name] == p.default, p.name
        assert comment[p.name][0] == str(p.default), f"{p.name} in the head comment"


def assert_same_choices(header: ParamsHeader, table) -> None:
    allowed, comment = header.allowed(), header.table()
    for p in _defines(table):
        assert allowed[p.name] == set(p.choices), p.name
        listed = [int(x) for x in re.findall(r"\d+", comment[p.name][1])]
        assert (listed[0], max(listed)) == (min(p.choices), max(p.choices)), \
            f"{p.name}: head comment says {comment[p.name][1]!r}"
