"""The import graph: no cycles (in-function imports included, so that none of them is there to
break one), and the command line starts without JAX."""
import ast
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent / "jaxgran"
# in-function imports kept on purpose, for start-up time only (each is also an edge of the graph
# below, so none can be hiding a cycle): the command line loads JAX inside main() (Ctrl-C while it
# loads is one line), the reproduce CLI its runner, and plotting matplotlib
LAZY = {"jaxgran.cli", "jaxgran.ensemble", "jaxgran.reproduce"}


def _modules():
    mods = {}
    for p in ROOT.rglob("*.py"):
        name = ".".join(p.with_suffix("").relative_to(ROOT.parent).parts)
        mods[name.removesuffix(".__init__")] = p
    return mods


def _graph():
    mods = _modules()
    top, inner = {m: set() for m in mods}, {m: set() for m in mods}
    for m, p in mods.items():
        pkg = m if p.name == "__init__.py" else m.rsplit(".", 1)[0]
        tree = ast.parse(p.read_text())
        toplevel = set(map(id, tree.body))
        for node in ast.walk(tree):
            if isinstance(node, ast.ImportFrom):
                base = node.module or ""
                if node.level:
                    b = pkg
                    for _ in range(node.level - 1):
                        b = b.rsplit(".", 1)[0]
                    base = b + ("." + node.module if node.module else "")
                targets = [base + "." + a.name if base + "." + a.name in mods else base for a in node.names]
            elif isinstance(node, ast.Import):
                targets = [a.name for a in node.names]
            else:
                continue
            targets = {t for t in targets if t in mods and t != m and t != "jaxgran"}
            (top if id(node) in toplevel else inner)[m].update(targets)
    return mods, top, inner


def _cycles(g):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, n = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = n[0]
        n[0] += 1
        stack.append(v)
        on.add(v)
        for w in g[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in g:
        if v not in index:
            visit(v)
    return out


def test_the_import_graph_has_no_cycles_even_through_in_function_imports():
    mods, top, inner = _graph()
    assert len(mods) > 25 and top["jaxgran.core"] >= {"jaxgran.integrate", "jaxgran.native", "jaxgran.initial"} and "jaxgran.core" in top["jaxgran.driver"]
    assert _cycles({m: top[m] | inner[m] for m in mods}) == []


def test_in_function_imports_of_jaxgran_modules_are_only_the_start_up_ones():
    _, _, inner = _graph()
    assert {m for m, t in inner.items() if t} <= LAZY, {m: sorted(t) for m, t in inner.items() if t}


def test_the_walker_sees_a_cycle():
    """The check can fail: a two-module cycle is found."""
    assert _cycles({"a": {"b"}, "b": {"a"}, "c": {"a"}}) == [["a", "b"]]


def test_the_command_line_and_the_package_import_without_jax():
    code = ("import sys, jaxgran, jaxgran.cli, jaxgran.errors; "
            "print(sorted(m for m in ('jax', 'numpy', 'h5py', 'matplotlib') if m in sys.modules))")
    q = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert q.returncode == 0, q.stderr
    assert q.stdout.strip() == "[]", q.stdout


# module-level names that are not jaxgran objects (their private names are theirs to use)
_FOREIGN = {"os", "sys", "np", "jnp", "jax", "lax", "h5py", "optax", "math", "ctypes", "signal", "subprocess",
            "dataclasses", "functools", "inspect", "threading", "importlib", "typing", "pytest", "json"}
# a class's own instances inside its own module (Run.create/open fill a Run; regrow is the
# Simulation's own helper; x64 marks the functions it wraps)
_OWN = {("runner.py", "run"), ("driver.py", "sim"), ("precision.py", "wrapped")}


def test_no_private_attribute_of_another_modules_object_is_used():
    root = ROOT.parent
    bad = []
    for d in ("jaxgran", "tests", "benchmarks", "experiments"):
        for p in (root / d).rglob("*.py"):
            for node in ast.walk(ast.parse(p.read_text())):
                if not (isinstance(node, ast.Attribute) and node.attr.startswith("_") and not node.attr.startswith("__")):
                    continue
                v = node.value
                if isinstance(v, ast.Attribute) or (     # jg.native._state, self.engine._x: always another's
                        isinstance(v, ast.Name) and v.id not in ("self", "cls") and v.id not in _FOREIGN
                        and (p.name, v.id) not in _OWN):
                    bad.append(f"{p.relative_to(root)}:{node.lineno}: {ast.unparse(node)}")
    assert not bad, bad


def test_the_coefficients_are_named_once_and_bound_by_name():
    """Reordering the registry's coefficient list must not swap coefficients anywhere."""
    import dataclasses
    from jaxgran import config, contact, scene, submodels
    assert scene.PAIR_TABLES is submodels.COEFFS and config.WALL_COEFFS is submodels.COEFFS
    assert {f.name for f in dataclasses.fields(contact.Coeffs)} == set(submodels.COEFFS)
    src = (ROOT / "contact.py").read_text()
    import re
    assert not re.search(r"Coeffs\(\*(?!\*)", src)   # positional binding is what could swap them


# the modules that hold the engine and the neighbour builder: the core builds and keeps them, the
# engine's module defines the engine (which builds its builder), the builder's module the builder
ENGINE_HOMES = ("jaxgran/core.py", "jaxgran/integrate.py", "jaxgran/neighbours.py")


def _engine_uses(path: Path) -> list:
    """Where ``path`` constructs Engine / NeighbourBuilder (beyond ``allowed``), imports them, or
    reaches through an ``.engine`` or ``.nb`` attribute."""
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        name = None
        if isinstance(node, ast.Call):
            f = node.func
            name = f.id if isinstance(f, ast.Name) else f.attr if isinstance(f, ast.Attribute) else None
            if name in ("Engine", "NeighbourBuilder"):
                out.append(f"{path.name}:{node.lineno} constructs {name}")
        elif isinstance(node, ast.ImportFrom) and any(a.name in ("Engine", "NeighbourBuilder") for a in node.names):
            out.append(f"{path.name}:{node.lineno} imports the engine or the builder")
        elif isinstance(node, ast.Attribute) and node.attr in ("engine", "nb") and isinstance(node.ctx, ast.Load):
            out.append(f"{path.name}:{node.lineno} reaches through .{node.attr}")
    return out


def test_the_core_is_the_only_way_into_the_engine():
    """Outside jaxgran/core.py (and the modules that define the engine and the builder) nothing
    constructs the engine or the neighbour builder or reaches through ``.engine`` / ``.nb``: the
    library, its harnesses, benchmarks, experiments and tests all compute through jaxgran.core."""
    top = ROOT.parent
    files = [p for d in ("jaxgran", "benchmarks", "experiments", "tests") for p in (top / d).rglob("*.py")]
    bad = []
    for p in files:
        rel = str(p.relative_to(top))
        if rel not in ENGINE_HOMES + ("tests/test_imports.py",):
            bad += _engine_uses(p)
    assert not bad, bad


def test_the_engine_rule_sees_a_reach_through(tmp_path):
    p = tmp_path / "x.py"
    p.write_text("from jaxgran.integrate import Engine\ne = Engine(sc)\nsim.engine.nb.grown(c, 1)\n")
    assert len(_engine_uses(p)) == 4


def layers() -> dict:
    """{module: layer}: 0 for a module importing no other jaxgran module, else one above the
    highest layer it imports (in-function imports included; a subpackage counts as a module)."""
    mods, top, inner = _graph()
    g = {m: top[m] | inner[m] for m in mods}
    memo = {}

    def depth(m):
        if m not in memo:
            memo[m] = 1 + max((depth(t) for t in g[m] if t in mods), default=-1)
        return memo[m]
    return {m.removeprefix("jaxgran."): depth(m) for m in mods if m != "jaxgran"}


def test_the_layer_table_of_the_docs_is_the_import_graph():
    """docs/api.md's "Module layers" table lists every module at the layer the import graph puts it."""
    text = (ROOT.parent / "docs" / "api.md").read_text()
    table = text[text.index("## Module layers"):]
    table = table[:table.index("\n\n", table.index("|---"))]
    listed = {}
    for row in table.splitlines():
        cells = [c.strip() for c in row.strip("|").split("|")]
        if len(cells) >= 2 and cells[0].isdigit():
            for name in cells[1].split(","):
                listed[name.strip().strip("`")] = int(cells[0])
    want = layers()
    assert listed == want, {m: (listed.get(m), want.get(m)) for m in set(listed) | set(want)
                            if listed.get(m) != want.get(m)}


if __name__ == "__main__":
    # print the table's rows: python tests/test_imports.py
    by = {}
    for m, k in sorted(layers().items()):
        by.setdefault(k, []).append(f"`{m}`")
    for k in sorted(by):
        print(f"| {k} | {', '.join(by[k])} |")
