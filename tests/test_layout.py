"""The repository's layout rules (docs/architecture.md), checked on the source itself.

- Floors, lowest first: common, models, scenarios, rag, vlm, skills, systems, diagrams,
  benchmarks, cli (every argparse definition); app.py on top. A module imports only its own floor or lower ones
  (imports inside functions count too).
- No import cycles between the project's modules.
- Every module under systems/ defines a System (a LeafSystem or a Diagram subclass).
- No module (tests included) is longer than 700 lines; nothing edits sys.path.
"""
from __future__ import annotations

import ast
from pathlib import Path

import networkx as nx
import pytest

from common.paths import REPO

FLOORS = ["common", "models", "scenarios", "rag", "vlm", "skills", "systems", "diagrams", "benchmarks", "cli"]
MAX_LINES = 700


def project_modules() -> dict[str, Path]:
    out = {}
    for floor in FLOORS:
        for path in sorted((REPO / floor).rglob("*.py")):
            if "generated" in path.parts:
                continue
            parts = path.relative_to(REPO).with_suffix("").parts
            name = ".".join(parts[:-1] if parts[-1] == "__init__" else parts)
            out[name] = path
    out["app"] = REPO / "app.py"
    return out


MODULES = project_modules()


def imports_of(path: Path) -> set[str]:
    """The project modules `path` imports (anywhere in the file)."""
    found = set()
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
            names = [node.module] + [f"{node.module}.{a.name}" for a in node.names]
        else:
            continue
        for name in names:
            if name in MODULES:
                found.add(name)
    return found


def floor_of(module: str) -> int:
    top = module.split(".")[0]
    return len(FLOORS) if top == "app" else FLOORS.index(top)


def test_no_module_imports_a_higher_floor():
    upward = [f"{m} imports {i}" for m, p in MODULES.items() for i in sorted(imports_of(p))
              if floor_of(i) > floor_of(m)]
    assert not upward, "\n".join(upward)


def test_the_project_has_no_import_cycles():
    graph = nx.DiGraph()
    for m, p in MODULES.items():
        for i in imports_of(p):
            if i != m and not m.startswith(i + "."):  # a package's own submodules are not a cycle
                graph.add_edge(m, i)
    cycles = list(nx.simple_cycles(graph))
    assert not cycles, cycles


@pytest.mark.parametrize("module", sorted(m for m in MODULES
                                          if m.startswith("systems.") and not MODULES[m].name == "__init__.py"))
def test_every_module_under_systems_defines_a_system(module):
    tree = ast.parse(MODULES[module].read_text(encoding="utf-8"))
    bases = {b.id if isinstance(b, ast.Name) else getattr(b, "attr", "")
             for n in tree.body if isinstance(n, ast.ClassDef) for b in n.bases}
    assert bases & {"LeafSystem", "Diagram"}, f"{module} defines no LeafSystem or Diagram"


def test_no_module_is_longer_than_700_lines():
    files = [*MODULES.values(), *sorted((REPO / "tests").glob("*.py"))]
    long = {str(p.relative_to(REPO)): n for p in files
            if (n := len(p.read_text(encoding="utf-8").splitlines())) > MAX_LINES}
    assert not long, long


def test_nothing_edits_sys_path():
    offenders = [m for m, p in MODULES.items() if "sys.path.insert" in p.read_text(encoding="utf-8")
                 or "sys.path.append" in p.read_text(encoding="utf-8")]
    offenders += [str(p.relative_to(REPO)) for p in (REPO / "tests").glob("*.py")
                  if p.name != "test_layout.py" and "sys.path.insert" in p.read_text(encoding="utf-8")]
    assert not offenders, offenders


def test_every_benchmark_refuses_to_run_another_checkouts_code():
    """Each benchmark script checks, before it runs, that the code it imports is its own
    checkout's (from a git worktree, `python benchmarks/X.py` would otherwise measure the
    editable install's checkout)."""
    scripts = [p for p in sorted((REPO / "benchmarks").glob("*.py")) if p.name != "__init__.py"]
    missing = [p.name for p in scripts if "check_checkout(__file__)" not in p.read_text(encoding="utf-8")]
    assert scripts and not missing, missing


def test_check_checkout_exits_with_one_line_naming_both_checkouts(tmp_path, capsys):
    from common.paths import check_checkout

    check_checkout(str(REPO / "benchmarks" / "fetch_expert.py"))  # its own checkout: nothing
    other = tmp_path / "worktree"
    (other / "common").mkdir(parents=True)
    (other / "common" / "paths.py").write_text("")
    (other / "benchmarks").mkdir()
    with pytest.raises(SystemExit) as e:
        check_checkout(str(other / "benchmarks" / "fetch_expert.py"))
    assert e.value.code == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and str(other) in err and str(REPO) in err and "PYTHONPATH" in err
