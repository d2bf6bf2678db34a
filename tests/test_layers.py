"""The layers import only what is below them (docs/architecture.md): the
composition (`camon.tools`) is at the top, the simulator builds on the
protocol and the bus alone, and how a team decides is chosen in one place."""

import ast
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent

# Each package, and the packages of this project it may import.
MAY_IMPORT = {
    "camon.protocol": {"camon.protocol"},
    "camon.bus": {"camon.protocol", "camon.bus"},
    "camon.planning": {"camon.protocol", "camon.planning"},
    "camon.robot": {"camon.protocol", "camon.bus", "camon.planning", "camon.robot"},
    "camon.team": {"camon.protocol", "camon.bus", "camon.planning", "camon.robot", "camon.team"},
    "sim_server": {"camon.protocol", "camon.bus", "sim_server"},
    "agent_process": {"camon.protocol", "camon.bus", "camon.planning", "camon.robot", "camon.team",
                      "agent_process"},
}
# Where an organization may be named in a comparison: the organizations themselves.
ORGANIZATIONS = {"camon/team/organization.py", "camon/team/dynamic_leader.py", "camon/team/baselines.py"}


def _modules() -> list[tuple[str, Path]]:
    out = []
    for top in ("camon", "sim_server", "agent_process"):
        for p in sorted((ROOT / top).rglob("*.py")):
            out.append((".".join(p.relative_to(ROOT).with_suffix("").parts), p))
    return out


def _package(module: str) -> str | None:
    for pkg in sorted(MAY_IMPORT, key=len, reverse=True):
        if module == pkg or module.startswith(pkg + "."):
            return pkg
    if module.startswith("camon.tools") or module == "camon.tools":
        return "camon.tools"
    return None


def _imports(path: Path) -> list[tuple[int, str]]:
    out = []
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out.append((node.lineno, node.module))
    return out


def test_every_layer_imports_only_what_is_below_it():
    wrong = []
    for module, path in _modules():
        pkg = _package(module)
        if pkg not in MAY_IMPORT:
            continue  # camon.tools and the package roots compose everything
        for line, name in _imports(path):
            target = _package(name) or ("camon" if name == "camon" else None)
            if target is not None and target not in MAY_IMPORT[pkg]:
                wrong.append(f"{path.relative_to(ROOT)}:{line} imports {name}")
    assert not wrong, "\n".join(wrong)


def test_the_layer_check_sees_a_wrong_import(tmp_path):
    bad = tmp_path / "x.py"
    bad.write_text("import os\nfrom camon.tools.launcher import RunConfig\n")
    assert _imports(bad) == [(1, "os"), (2, "camon.tools.launcher")]
    assert _package("camon.tools.launcher") == "camon.tools" not in MAY_IMPORT["sim_server"]


def test_nothing_runs_the_simulator_package_as_a_program_of_tools():
    for _, path in _modules():
        assert "sim_server.inprocess" not in path.read_text(), path


def _org_comparisons(tree: ast.AST) -> list[int]:
    """Lines comparing with an `Organization.X` or an `org`/`organization` name."""
    lines = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Compare):
            for side in (node.left, *node.comparators):
                named = isinstance(side, ast.Attribute) and isinstance(side.value, ast.Name) \
                    and side.value.id == "Organization"
                org = (isinstance(side, ast.Name) and side.id in ("org", "organization")) or \
                    (isinstance(side, ast.Attribute) and side.attr in ("org", "organization"))
                if named or org:
                    lines.append(node.lineno)
                    break
    return lines


def test_an_organization_is_chosen_in_one_place():
    found = []
    for _, path in _modules():
        rel = str(path.relative_to(ROOT))
        if rel in ORGANIZATIONS or rel.startswith("camon/tools/"):
            continue  # the tools compare organizations' results, not decide as one
        found += [f"{rel}:{n}" for n in _org_comparisons(ast.parse(path.read_text()))]
    assert not found, "\n".join(found)
    assert _org_comparisons(ast.parse("if self.org == Organization.CAMON: pass")) == [1]
    assert _org_comparisons(ast.parse("if org != 'x': pass")) == [1]


def test_no_module_is_over_450_lines_but_the_house_generator():
    """The size this project set itself, so that a module stays readable in
    one sitting; the house generator is one long table of rules."""
    long = {str(p.relative_to(ROOT)): n for _, p in _modules()
            if (n := len(p.read_text().splitlines())) > 450 and p.name != "houses.py"}
    assert long == {}, long
