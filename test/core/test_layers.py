"""blf_core's layers are a fact of its imports (ast over the sources, nothing imported):
no module imports from a layer above its own, there is no import cycle, no module imports
another module's private name, and no function in src/ is longer than 80 lines."""

import ast

import pytest

from helpers import ROOT

SRC = ROOT / "src"
CORE = SRC / "blf_core" / "blf_core"

LAYERS = [
    ("errors", "limits", "params"),
    ("kernels",),
    ("model",),
    ("scenario",),
    ("control",),
    ("protocol",),
    ("record",),
    ("engine",),
    ("tools",),
    ("studies",),
]
"""Bottom to top; a module may import from its own layer and the ones below (blf_core/__init__.py)."""
RANK = {name: k for k, names in enumerate(LAYERS) for name in names}
MAX_FUNCTION_LINES = 80


def module_name(path):
    parts = list(path.relative_to(CORE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path):
    """(line, imported module, names) of every blf_core import in *path*, relative ones resolved."""
    name = module_name(path).split(".")
    package = name if path.name == "__init__.py" else name[:-1]
    out = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = package[: len(package) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            if mod == "blf_core" or mod.startswith("blf_core."):
                out.append((node.lineno, mod, [a.name for a in node.names]))
        elif isinstance(node, ast.Import):
            out += [(node.lineno, a.name, []) for a in node.names if a.name.startswith("blf_core")]
    return out


def targets(mod, names, known):
    """The modules an import statement depends on: ``from blf_core.x import y`` is blf_core.x.y when
    that is a module, else blf_core.x (a package's __init__ is only a dependency when imported)."""
    subs = [f"{mod}.{n}" for n in names if f"{mod}.{n}" in known]
    return subs or [mod]


def layer(mod):
    parts = mod.split(".")
    return parts[1] if len(parts) > 1 else None


def graph():
    files = {module_name(p): p for p in sorted(CORE.rglob("*.py"))}
    return files, {
        m: [(line, t) for line, mod, names in imports(p) for t in targets(mod, names, files)] for m, p in files.items()
    }


def test_every_subpackage_is_a_layer_and_says_what_it_may_import():
    files, _ = graph()
    tops = {layer(m) for m in files if layer(m)}
    assert tops == set(RANK), f"subpackages/modules without a layer: {sorted(tops - set(RANK))}"
    for name in RANK:
        init = CORE / name / "__init__.py"
        if init.exists():
            doc = ast.get_docstring(ast.parse(init.read_text())) or ""
            assert "import" in doc, f"{init}: the docstring must say what the layer may import"


def test_no_import_goes_up_a_layer():
    _, deps = graph()
    up = [
        f"{m}:{line} imports {t}"
        for m, ds in deps.items()
        for line, t in ds
        if layer(m) and layer(t) and RANK[layer(t)] > RANK[layer(m)]
    ]
    assert not up, "imports from a higher layer:\n" + "\n".join(up)


def test_there_is_no_import_cycle():
    _, deps = graph()
    state, cycles = {}, []

    def visit(m, path):
        state[m] = 1
        for _, t in deps.get(m, []):
            if state.get(t) == 1:
                cycles.append(" -> ".join(path[path.index(t) :] + [t]))
            elif t in deps and not state.get(t):
                visit(t, path + [t])
        state[m] = 2

    for m in deps:
        if not state.get(m):
            visit(m, [m])
    assert not cycles, "import cycles:\n" + "\n".join(cycles)


def test_the_checks_see_a_violation(tmp_path, monkeypatch):
    """The checks can fail: a model module that imports the engine is caught, both ways."""
    fake = tmp_path / "blf_core"
    for sub in ("model", "engine"):
        (fake / sub).mkdir(parents=True)
        (fake / sub / "__init__.py").write_text('"""May import nothing."""\n')
    (fake / "__init__.py").write_text("")
    (fake / "model" / "graph.py").write_text("from blf_core.engine.run import go\n")
    (fake / "engine" / "run.py").write_text("from blf_core.model import graph\n")
    monkeypatch.setitem(globals(), "CORE", fake)
    with pytest.raises(AssertionError, match="model.graph:1 imports blf_core.engine.run"):
        test_no_import_goes_up_a_layer()
    with pytest.raises(AssertionError, match="import cycles"):
        test_there_is_no_import_cycle()


def test_no_module_imports_another_modules_private_name():
    bad = []
    for p in sorted(SRC.rglob("*.py")):
        if "build" in p.parts:
            continue
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("blf_"):
                bad += [
                    f"{p.relative_to(SRC)}:{node.lineno} {node.module}.{a.name}"
                    for a in node.names
                    if a.name.startswith("_") and not a.name.startswith("__")
                ]
    assert not bad, "private names imported from another module:\n" + "\n".join(bad)


def test_no_function_in_src_is_longer_than_80_lines():
    long = []
    for p in sorted(SRC.rglob("*.py")):
        if "build" in p.parts:
            continue
        for node in ast.walk(ast.parse(p.read_text(), str(p))):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                n = node.end_lineno - node.lineno + 1
                if n > MAX_FUNCTION_LINES:
                    long.append(f"{p.relative_to(SRC)}:{node.lineno} {node.name}: {n} lines")
    assert not long, f"functions over {MAX_FUNCTION_LINES} lines:\n" + "\n".join(long)
