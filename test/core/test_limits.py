"""blf_core.limits and the table "Bounds" of docs/TROUBLESHOOTING.md hold together: every bound
of the module has its row with its value, every row names a bound of the module, and the bound
is read where the row says it is checked."""

import re

from blf_core import limits

from helpers import ROOT

DOC = ROOT / "docs" / "TROUBLESHOOTING.md"


def _bounds():
    return {k: v for k, v in vars(limits).items() if k.isupper() and not k.startswith("_")}


def _rows():
    text = DOC.read_text().split("## Bounds", 1)[1].split("\n## ", 1)[0]
    rows = {}
    for line in text.splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if len(cells) == 4 and cells[0].startswith("`"):
            for name in re.findall(r"`([A-Z_]+)`", cells[0]):
                rows[name] = cells
    return rows


def _numbers(v):
    if isinstance(v, dict):
        return [x for lo_hi in v.values() for x in lo_hi]
    return list(v) if isinstance(v, tuple) else [v]


def test_every_bound_has_its_row_and_every_row_its_bound():
    bounds, rows = _bounds(), _rows()
    assert sorted(bounds) == sorted(rows), sorted(set(bounds) ^ set(rows))


def test_every_row_states_its_bounds_value():
    rows = _rows()
    for name, v in _bounds().items():
        value = rows[name][1]
        for x in _numbers(v):
            shown = {f"{x:g}", str(x), f"{int(x)}" if float(x).is_integer() else f"{x:g}"}
            assert any(re.search(rf"(?<![0-9.e+]){re.escape(s)}(?![0-9])", value) for s in shown), (name, x, value)


def test_every_bound_is_read_where_its_row_says():
    src = ROOT / "src"
    for name, cells in _rows().items():
        for where in re.findall(r"`([a-z_/]+\.py)`", cells[3]):
            (path,) = [p for p in src.rglob(where.split("/")[-1]) if str(p).endswith(where) and "build" not in p.parts]
            assert name in path.read_text(), (name, where)
