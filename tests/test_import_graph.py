"""The package's layers point down only: no import cycle (between modules or between
packages), no module importing one above it.

The layers, bottom to top (a module may import its own layer and those below it). A new
module gets its line here; a module that matches no line fails the test.
"""

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).parent.parent / "sphks"

LAYERS = [
    # process settings and the jax-md import shim (no sphks imports at all)
    ["sphks._jax_md", "sphks._xla_cpu", "sphks._compilation_cache", "sphks.process",
     "sphks.parameters",                                 # and the parameter declarations
     "sphks.hydraulic_laws"],                            # and the study's ks-n relations
    ["sphks.physics"],                                   # per-pair physics terms
    ["sphks.case"],                                      # Model, Domain, Params, State, Case
    ["sphks.geometry"],                                  # builders, roughness, the layout cell
    ["sphks.io"],                                        # file formats
    # the neighbour space and lists, the right-hand side composed over them, the integrator
    ["sphks.space", "sphks.neighbours", "sphks.rebuild", "sphks.rhs", "sphks.integrate",
     "sphks.step"],
    ["sphks.driver", "sphks.batch"],                     # single and batched run loops
    ["sphks.calibration_settings", "sphks.atlas_settings"],   # plain data
    # TOML -> Case, Settings; what a config needs of the machine (memory, step counts, its
    # speed) and the rules of thumb validate advises
    ["sphks.config", "sphks.resources", "sphks.throughput", "sphks.advice"],
    # the channel table, a run file's table (with its config), figures
    ["sphks.analysis", "sphks.plots", "sphks.validation"],
    ["sphks.calibration", "sphks.sweep"],                # workflows
    ["sphks.atlas"],                                     # the atlas: layouts measured by
                                                         # the calibration's steady runner
    ["sphks.cli", "sphks"],                              # the command line, the public API
]
APART = [("sphks.calibration", "sphks.sweep")]   # neither workflow imports the other
# Function-local imports of the package's own modules are allowed only here: the command
# line loads a subcommand's modules when it runs it (sphks.plots brings matplotlib,
# sphks.calibration optax: their import times in docs/performance.md).
LOCAL_IMPORTS_ALLOWED = {"sphks.cli"}


def module_names():
    for path in sorted(PACKAGE.rglob("*.py")):
        parts = path.relative_to(PACKAGE.parent).with_suffix("").parts
        yield ".".join(parts[:-1] if parts[-1] == "__init__" else parts), path


MODULES = dict(module_names())


def layer_of(module: str) -> int:
    best, layer = "", None
    for k, names in enumerate(LAYERS):
        for name in names:
            if (module == name or module.startswith(name + ".")) and len(name) > len(best):
                best, layer = name, k
    if layer is None:
        raise AssertionError(f"{module} is in no layer of tests/test_import_graph.py")
    return layer


def imports_of(module: str, path: Path):
    """(imported sphks module, line, whether inside a function) for every import."""
    package = module if path.name == "__init__.py" else module.rsplit(".", 1)[0]
    tree = ast.parse(path.read_text())
    local = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
            local.update(id(n) for n in ast.walk(node) if n is not node)
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")
                base = base[:len(base) - node.level + 1]
                stem = ".".join(base + ([node.module] if node.module else []))
            else:
                stem = node.module or ""
            # "from . import x" names a module x when there is one
            targets = [f"{stem}.{a.name}" if f"{stem}.{a.name}" in MODULES else stem
                       for a in node.names]
        else:
            continue
        for target in targets:
            if target == "sphks" or target.startswith("sphks."):
                while target not in MODULES:
                    target = target.rsplit(".", 1)[0]
                yield target, node.lineno, id(node) in local


EDGES = {module: list(imports_of(module, path)) for module, path in MODULES.items()}


def test_every_module_has_a_layer():
    for module in MODULES:
        layer_of(module)


@pytest.mark.parametrize("module", sorted(MODULES))
def test_nothing_imports_upward(module):
    for target, line, _ in EDGES[module]:
        assert layer_of(target) <= layer_of(module), (
            f"{module} (line {line}) imports {target}, a layer above it")


def test_workflows_keep_apart():
    for a, b in APART:
        for x, y in ((a, b), (b, a)):
            for module, edges in EDGES.items():
                if module == x or module.startswith(x + "."):
                    hits = [t for t, _, _ in edges if t == y or t.startswith(y + ".")]
                    assert not hits, f"{module} imports {hits}"


def test_no_function_local_imports_of_the_package():
    for module, edges in EDGES.items():
        if module in LOCAL_IMPORTS_ALLOWED:
            continue
        local = [(t, line) for t, line, inside in edges if inside]
        assert not local, f"{module} imports {local} inside functions"


def test_no_import_cycle():
    graph = {m: sorted({t for t, _, _ in edges if t != m}) for m, edges in EDGES.items()}
    state = {}

    def visit(node, trail):
        state[node] = "open"
        for nxt in graph[node]:
            if state.get(nxt) == "open":
                cycle = trail[trail.index(nxt):] + [nxt]
                raise AssertionError("import cycle: " + " -> ".join(cycle))
            if nxt not in state:
                visit(nxt, trail + [nxt])
        state[node] = "done"

    for node in graph:
        if node not in state:
            visit(node, [node])


def package_of(module: str) -> str:
    """The package a module belongs to: sphks.analysis, sphks.physics, sphks.geometry,
    sphks.io, sphks.calibration; a top-level module (sphks.config, sphks.step, sphks) is
    its own node."""
    return ".".join(module.split(".")[:2])


def find_cycle(graph: dict) -> list | None:
    """One cycle of ``graph`` (node -> nodes it imports) as [a, b, ..., a], or None."""
    state = {}

    def visit(node, trail):
        state[node] = "open"
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == "open":
                return trail[trail.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt, trail + [nxt])
                if found:
                    return found
        state[node] = "done"
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node, [node])
            if found:
                return found
    return None


def package_graph() -> dict:
    """package -> {imported package: the first (module, line, target) that imports it}."""
    graph = {}
    for module, edges in EDGES.items():
        for target, line, _ in edges:
            a, b = package_of(module), package_of(target)
            if a != b:
                graph.setdefault(a, {}).setdefault(b, (module, line, target))
    return graph


def test_no_import_cycle_between_packages():
    """A package imports another only one way round: no package reaches itself through
    others (sphks.analysis -> sphks.config -> sphks.analysis, say), even where every
    module-level import points down."""
    graph = package_graph()
    cycle = find_cycle(graph)
    if cycle:
        hops = [f"{a} -> {b} ({graph[a][b][0]}, line {graph[a][b][1]})"
                for a, b in zip(cycle, cycle[1:])]
        raise AssertionError("package import cycle: " + "; ".join(hops))


def test_the_checks_see_an_upward_import():
    """The checker itself: a made-up upward import and a made-up cycle are caught."""
    assert layer_of("sphks.sweep") > layer_of("sphks.driver")
    assert any(t == "sphks.batch" for t, _, _ in EDGES["sphks.sweep"])
    assert ("sphks.driver", "sphks.io") in {(m, t) for m, e in EDGES.items() for t, _, _ in e}
    with pytest.raises(AssertionError, match="in no layer"):
        layer_of("elsewhere.module")
    assert package_of("sphks.physics.wall_models.log_law") == "sphks.physics"
    assert package_of("sphks.config") == "sphks.config" and package_of("sphks") == "sphks"
    made_up = {"sphks.analysis": {"sphks.config"}, "sphks.config": {"sphks.settings"},
               "sphks.settings": {"sphks.analysis"}, "sphks.io": {"sphks.physics"}}
    assert find_cycle(made_up) == ["sphks.analysis", "sphks.config", "sphks.settings",
                                   "sphks.analysis"]
    assert find_cycle({"sphks.io": {"sphks.physics"}, "sphks.physics": set()}) is None
