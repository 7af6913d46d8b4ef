"""The house plan, checked on the source: which module imports which (every import
statement, at any depth, read with ``ast``; ``if TYPE_CHECKING:`` blocks excepted).

- beaconlib has no import cycle, module by module or package by package;
- ``beaconlib.sim`` imports none of the method packages, and the method packages none of
  each other except ``baselines`` -> ``network`` (the kernel-SVM baseline is seed 003's
  disc classifier on a floor plan);
- beaconlib imports nothing of the service, the worker, a web, database or Rerun library;
- the service and the worker import beaconlib only through its facade and never each other;
- in the service, the pages and the API's routers stand side by side: neither imports the
  other, and only ``service.app`` imports the routers;
- the service's reads and small writes live in ``service.queries`` (one module per entity),
  below everything that serves a request: it imports no router, page, action or submission,
  and nothing but ``service.queries`` builds a SELECT on a table of runs, jobs, maps,
  experiments or artifacts in the routers and pages;
- no import inside a function, except the few listed with their reason;
- every service module with logic has its test module, where the tests mirror it
  (``service/queries/maps.py`` -> ``tests/service/queries/test_maps.py``) or where
  ``TESTED_ELSEWHERE`` says (a suite that tests one concern across modules).
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

import beaconlib

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("nbp", "baselines", "selection", "network", "survey", "placement")
# the kernel-SVM baseline is seed 003's disc classifier on a floor plan; a survey runs seed
# 003's discs on fingerprints and trains seed 000's localizer on the fitted simulator; its keep-k
# study ranks transmitters by seed 002's CRLB; the fixed-placement runners take an optimized
# placement (and the learned one its warm start) from the placement engine
ALLOWED_METHOD_EDGES = {("baselines", "network"), ("survey", "network"), ("survey", "nbp"), ("survey", "selection"),
                        ("baselines", "placement"), ("nbp", "placement")}
# (module, imported module): why it is imported in a function
LOCAL_IMPORTS = {
    ("beaconlib.sim.layouts", "torch"): "the service reads layouts and never needs torch",
    ("beaconlib.nbp.training", "torch._dynamo"): "only when training.compile is on",
    # the client commands (--help, submit, maps, runs) answer in well under a second: torch
    # (seconds to import) and what needs it load only in the commands that run models (#23)
    ("worker.cli", "torch"): "only run and serve fix torch's thread pool",
    ("worker.cli", "worker.runner"): "only run trains",
    ("worker.cli", "worker.serve"): "only run (a sweep's group size) and serve",
    ("worker.sweep", "worker.runner"): "submit expands and checks a sweep without torch",
    # the service starts without them (0.8 CPU-s of each start, a371626): ezdxf loads with the
    # first DXF drawing read, rerun-sdk with the first experiment recording rendered
    ("beaconlib.sim.drawings", "ezdxf"): "loaded with the first DXF drawing",
    ("beaconlib.sim.drawings", "ezdxf.filemanagement"): "loaded with the first DXF drawing",
    (
        "service.pages.experiments",
        "service.pages",
    ): "service.pages.recording (rerun-sdk) loads with the first recording",
}
SCIENCE_LIBRARIES = {
    "numpy", "torch", "scipy", "sklearn", "pydantic", "pydantic_core", "beaconlib",
    # floor plans from SVG drawings (beaconlib.sim.drawings): paths, shapes, transforms and the
    # viewBox, pure Python, MIT; no SVG parser of our own
    "svgelements",
    # floor plans from DXF drawings (beaconlib.sim.drawings) and PNG masks (beaconlib.sim.masks):
    # file parsers only, no web, database or recording
    "ezdxf", "PIL",
}


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _type_checking(node: ast.AST) -> bool:
    return isinstance(node, ast.If) and "TYPE_CHECKING" in ast.unparse(node.test)


def imports(path: Path) -> list[tuple[str, bool, list[str]]]:
    """(imported module, inside a function?, names) for every import in ``path``."""
    out: list[tuple[str, bool, list[str]]] = []

    def visit(node: ast.AST, in_function: bool) -> None:
        for child in ast.iter_child_nodes(node):
            if _type_checking(child):
                continue
            if isinstance(child, ast.Import):
                out.extend((a.name, in_function, []) for a in child.names)
            elif isinstance(child, ast.ImportFrom) and child.level == 0 and child.module:
                out.append((child.module, in_function, [a.name for a in child.names]))
            visit(child, in_function or isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda))

    visit(ast.parse(path.read_text()), False)
    return out


def modules(package: str) -> dict[str, Path]:
    return {module_name(p): p for p in (ROOT / package).rglob("*.py") if "migrations" not in p.parts}


BEACONLIB = modules("beaconlib")


def beaconlib_graph() -> dict[str, set[str]]:
    """Module -> the beaconlib modules it imports (``from beaconlib.sim import maps``
    counts as ``beaconlib.sim.maps``)."""
    graph: dict[str, set[str]] = {}
    for name, path in BEACONLIB.items():
        edges = set()
        for target, _, names in imports(path):
            if not target.startswith("beaconlib"):
                continue
            subs = {f"{target}.{n}" for n in names if f"{target}.{n}" in BEACONLIB}
            edges |= subs or {target}
        graph[name] = edges - {name}
    return graph


def group(module: str) -> str:
    """``beaconlib.sim.maps`` -> ``sim``; top-level modules are their own group."""
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "facade"


def cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """A cycle of ``graph`` (a list of nodes) or None (depth-first search)."""
    state: dict[str, int] = {}
    stack: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        stack.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return stack[stack.index(nxt):] + [nxt]
            if nxt not in state and (found := visit(nxt)):
                return found
        stack.pop()
        state[node] = 2
        return None

    for node in sorted(graph):
        if node not in state and (found := visit(node)):
            return found
    return None


def test_cycle_finder_finds_a_planted_cycle():
    assert cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}}) == ["a", "b", "c", "a"]
    assert cycle({"a": {"b"}, "b": {"c"}, "c": set()}) is None


def test_beaconlib_has_no_module_cycle():
    graph = {m: e for m, e in beaconlib_graph().items() if m != "beaconlib"}  # the facade imports all
    assert cycle(graph) is None


def test_beaconlib_packages_form_no_cycle_and_point_one_way():
    packages: dict[str, set[str]] = {}
    for module, edges in beaconlib_graph().items():
        if module == "beaconlib":
            continue
        packages.setdefault(group(module), set()).update(group(e) for e in edges if e != "beaconlib")
    for name in packages:
        packages[name].discard(name)
    assert cycle(packages) is None, packages
    sim_imports = {m: {group(e) for e in edges} for m, edges in beaconlib_graph().items() if group(m) == "sim"}
    for module, used in sim_imports.items():
        assert not used & {*METHODS, "experiments", "runnable"}, (module, used)
    for a in METHODS:
        for b in METHODS:
            if a != b and b in packages.get(a, ()):
                assert (a, b) in ALLOWED_METHOD_EDGES, f"{a} imports {b}"


def test_beaconlib_imports_only_science_libraries():
    stdlib = set(sys.stdlib_module_names)
    for name, path in BEACONLIB.items():
        for target, _, _ in imports(path):
            top = target.split(".")[0]
            assert top in SCIENCE_LIBRARIES or top in stdlib, f"{name} imports {target}"


@pytest.mark.parametrize("package, other", [("service", "worker"), ("worker", "service")])
def test_service_and_worker_import_beaconlib_only_through_its_facade(package, other):
    for name, path in modules(package).items():
        for target, _, names in imports(path):
            assert not target.startswith(other), f"{name} imports {target}"
            if target.startswith("beaconlib"):
                assert target == "beaconlib", f"{name} imports {target}: use the facade"
                missing = [n for n in names if n not in beaconlib.__all__]
                assert not missing, f"{name} imports {missing}, which the facade does not export"


def test_the_pages_and_the_api_stand_side_by_side():
    """The pages never import the API's routers (what both do is in ``service.actions``,
    ``service.sheets``, ``service.map_files``, ``service.params``...), and nothing below the
    routers imports them: only ``service.app`` mounts them."""
    for name, path in modules("service").items():
        if name.startswith("service.api"):
            assert not any(t.startswith("service.pages") for t, _, _ in imports(path)), f"{name} imports the pages"
        if name.startswith("service.api") or name == "service.app":
            continue
        for target, _, names in imports(path):
            reached = {target} | {f"{target}.{n}" for n in names}
            assert not any(t == "service.api" or t.startswith("service.api.") for t in reached), \
                f"{name} imports {target} {names}"


UPPER = ("service.api", "service.pages", "service.actions", "service.submission", "service.app", "service.sheets",
         "service.leaderboard")


def test_the_queries_sit_below_what_serves_a_request():
    for name, path in modules("service").items():
        if not name.startswith("service.queries"):
            continue
        for target, _, names in imports(path):
            reached = {target} | {f"{target}.{n}" for n in names}
            assert not any(t == u or t.startswith(u + ".") for t in reached for u in UPPER), \
                f"{name} imports {target} {names}: the queries are below it"


def test_the_routers_and_pages_read_through_the_queries():
    """No router or page imports the ORM records it would SELECT from (runs, jobs, maps,
    experiments, artifacts): those reads are ``service.queries``'s. (The worker routes'
    claim statement and the pages' sign-in sessions are their own modules' business.)"""
    tables = {"Run", "Job", "MapRecord", "Experiment", "Artifact"}
    allowed = {"service.api.worker": {"Artifact", "MapRecord", "Run"},  # the claim's prepared statement
               # type hints only
               "service.api.views": {"Artifact", "Job", "MapRecord", "Run"}, "service.api.experiments": {"Experiment"},
               "service.pages.runs": {"MapRecord"}}
    for name, path in modules("service").items():
        if not (name.startswith("service.api") or name.startswith("service.pages")):
            continue
        for target, _, names in imports(path):
            if target == "service.models":
                extra = set(names) & tables - allowed.get(name, set())
                assert not extra, f"{name} imports {sorted(extra)} from service.models: read through service.queries"


# service modules whose tests are a suite of their own: module -> (test module, why there)
TESTED_ELSEWHERE = {
    "service.__main__": ("tests/service/test_cli.py", "python -m service is the CLI"),
    "service.models": ("tests/service/test_migrations.py", "the tables, checked against the migrations"),
    "service.schemas": ("tests/service/test_schemathesis.py", "the request and response models, fuzzed"),
    "service.migrate": ("tests/service/test_migrations.py", "migrations, on both databases"),
    "service.clock": ("tests/service/test_queue.py", "lease expiry in the clock's time"),
    "service.artifacts": ("tests/security/test_artifact_store.py", "the store under attack"),
    "service.leaderboard": ("tests/security/test_leaderboard.py", "its grouping and cache, adversarially"),
    "service.serving": ("tests/security/test_serving.py", "slow headers against a real server"),
    "service.text": ("tests/security/test_control_characters.py", "control characters in every output"),
    "service.map_files": ("tests/security/test_upload_costs.py", "each reader's limits and refusals"),
    "service.api.deps": ("tests/service/api/test_misc.py", "the routes' dependencies, on every route"),
    "service.pages.session": ("tests/service/pages/test_security.py", "sessions, cookies and CSRF"),
    "service.pages.sign_in": ("tests/service/pages/test_security.py", "sign-in, its CSRF and its redirects"),
    "service.pages.assets": ("tests/service/pages/test_browser.py", "the Rerun viewer's files, in Chromium"),
}


def test_every_service_module_with_logic_has_its_tests():
    missing = []
    for name, path in modules("service").items():
        if path.name == "__init__.py":
            continue
        mirror = ROOT / "tests" / path.relative_to(ROOT).parent / f"test_{path.stem}.py"
        elsewhere = TESTED_ELSEWHERE.get(name)
        if elsewhere is not None:
            assert (ROOT / elsewhere[0]).is_file(), f"{name}: {elsewhere[0]} is gone"
            assert not mirror.is_file(), f"{name} has {mirror.relative_to(ROOT)}: drop it from TESTED_ELSEWHERE"
        elif not mirror.is_file():
            missing.append(f"{name} -> {mirror.relative_to(ROOT)}")
    assert not missing, "service modules without their test module: " + ", ".join(missing)


@pytest.mark.slow  # starts a process (docs/testing.md)
def test_facade_exports_exist_and_keep_torch_out_of_the_service():
    """The service imports the facade without torch; the lazy names load it on first use."""
    code = ("import sys, service.app, beaconlib; assert 'torch' not in sys.modules, 'torch imported'; "
            "[getattr(beaconlib, n) for n in beaconlib.__all__]; assert 'torch' in sys.modules")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_no_import_inside_a_function_but_the_listed_ones():
    found = set()
    for package in ("beaconlib", "service", "worker"):
        for name, path in modules(package).items():
            found |= {(name, target) for target, local, _ in imports(path) if local}
    unexpected = found - set(LOCAL_IMPORTS)
    assert not unexpected, unexpected
