"""app/'s three wings, asserted from the import graph (every import statement, lazy ones inside functions too):
world/ stands alone, web/ and studies/ stand on it and never on each other, and the shared top-level modules
stand on world/ only. `controllers/` is pure math: none of MuJoCo, viser, rerun or app/ inside it."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOP = {"app.cli", "app.telemetry", "app.usage", "app.warmup", "app.palette"}  # what both wings use (cli: the entry)


def module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imported_modules(path: Path) -> set[str]:
    """The dotted names `path` imports (relative imports resolved; `from P import m` counts P.m when m is a module)."""
    name = module_name(path)
    package = name if path.name == "__init__.py" else name.rpartition(".")[0]
    found = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = node.module or ""
            if node.level:
                anchor = package.split(".")[: len(package.split(".")) - node.level + 1]
                base = ".".join(anchor + ([node.module] if node.module else []))
            found.add(base)
            found.update(f"{base}.{alias.name}" for alias in node.names)
    return found


def graph(package: str) -> dict[str, set[str]]:
    modules = {module_name(p): p for p in (ROOT / package).rglob("*.py")}
    return {name: {m for m in imported_modules(p) if m in modules or m.split(".")[0] != package} for name, p in modules.items()}


def wing(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 2 or module in ("app.world", "app.web", "app.studies") else "top"


def test_every_module_of_app_lives_in_a_wing_or_is_a_shared_top_level_module():
    strays = [m for m in graph("app") if wing(m) == "top" and m not in TOP | {"app"}]
    assert not strays, f"modules at app/'s top that neither wing shares: {strays} (move them into world/, web/ or studies/)"
    assert {wing(m) for m in graph("app")} == {"top", "world", "web", "studies"}


def test_no_import_runs_up_from_world_or_across_between_web_and_studies():
    allowed = {"world": {"world"}, "web": {"world", "web", "top"}, "studies": {"world", "studies", "top"},
               "top": {"world", "top"}}  # fmt: skip
    edges = [(a, b) for a, targets in graph("app").items() for b in targets if b.startswith("app.")]
    assert ("app.web.live_loop", "app.world.session") in edges  # the graph is read, not empty
    bad = [f"{a} -> {b}" for a, b in edges if a != "app.cli" and b != "app" and wing(b) not in allowed[wing(a)]]
    assert not bad, "imports against the layering:\n" + "\n".join(bad)


def test_controllers_are_pure_math():
    banned = ("mujoco", "viser", "rerun", "app")
    imports = {m: sorted(t for t in targets if t.split(".")[0] in banned) for m, targets in graph("controllers").items()}
    assert any(targets for targets in graph("controllers").values())  # it does import (numpy, pinocchio, …)
    assert not any(imports.values()), {m: t for m, t in imports.items() if t}
