"""The package's layers, read from its source with ast (nothing is imported): no import circle
(imports inside functions included), runs.py at the bottom importing nothing of ours, the
backends over it alone, the report apart; and no constant defined in two Python files."""
import ast
import os
import re
from collections import defaultdict

from conftest import ROOT

PACKAGE = "critiq_retry"
SOURCE = os.path.join(ROOT, "python", "analysis")
TESTS = os.path.join(ROOT, "python", "tests")


def modules():
    """{module name: path} of every module of the package (its subpackages too)."""
    out = {}
    for folder, _, files in os.walk(SOURCE):
        if "__pycache__" in folder:
            continue
        rel = os.path.relpath(folder, SOURCE)
        package = ".".join([PACKAGE] + ([] if rel == "." else rel.split(os.sep)))
        for f in files:
            if f.endswith(".py"):
                out[package if f == "__init__.py" else f"{package}.{f[:-3]}"] = os.path.join(folder, f)
    return out


def imports(name, path, known):
    """The package's modules that `name` imports, anywhere in it (functions included)."""
    package = name if path.endswith("__init__.py") else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(ast.parse(open(path).read(), path)):
        if isinstance(node, ast.Import):
            for alias in node.names:
                if alias.name == PACKAGE or alias.name.startswith(PACKAGE + "."):
                    target = alias.name
                    while target not in known:
                        target = target.rsplit(".", 1)[0]
                    out.add(target)
        elif isinstance(node, ast.ImportFrom):
            if node.level:  # relative: from the module's package up
                base = package.split(".")[:len(package.split(".")) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            if module != PACKAGE and not module.startswith(PACKAGE + "."):
                continue
            for alias in node.names:  # a module by name, else a name the module defines
                out.add(f"{module}.{alias.name}" if f"{module}.{alias.name}" in known else module)
    out.discard(name)
    return out


def graph():
    known = modules()
    return {name: imports(name, path, known) for name, path in known.items()}


def cycle(edges):
    """One import circle as a list of modules, else None."""
    state, stack = {}, []

    def visit(n):
        state[n] = "open"
        stack.append(n)
        for m in sorted(edges.get(n, ())):
            if state.get(m) == "open":
                return stack[stack.index(m):] + [m]
            if m not in state:
                found = visit(m)
                if found:
                    return found
        stack.pop()
        state[n] = "done"
        return None

    for n in sorted(edges):
        if n not in state:
            found = visit(n)
            if found:
                return found
    return None


def test_the_checker_sees_lazy_and_relative_imports(tmp_path):
    (tmp_path / "a.py").write_text("def f():\n    from critiq_retry import b\n")
    (tmp_path / "b.py").write_text("from .c import x\n")
    (tmp_path / "c.py").write_text("import critiq_retry.a\n")
    known = {f"{PACKAGE}.{m}": str(tmp_path / f"{m}.py") for m in "abc"}
    edges = {n: imports(n, p, known) for n, p in known.items()}
    assert edges == {f"{PACKAGE}.a": {f"{PACKAGE}.b"}, f"{PACKAGE}.b": {f"{PACKAGE}.c"},
                     f"{PACKAGE}.c": {f"{PACKAGE}.a"}}
    assert cycle(edges) == [f"{PACKAGE}.a", f"{PACKAGE}.b", f"{PACKAGE}.c", f"{PACKAGE}.a"]


def test_no_import_circle():
    edges = graph()
    assert f"{PACKAGE}.experiment" in edges and f"{PACKAGE}.runs" in edges
    found = cycle(edges)
    assert found is None, "import circle: " + " -> ".join(found)


def test_the_layers():
    edges = graph()
    runs = f"{PACKAGE}.runs"
    assert edges[runs] == set(), f"runs.py is the bottom: it imports nothing of ours, not {edges[runs]}"
    for backend in ("local_backend", "ray_backend"):  # they run jobs through runs.py alone
        assert edges[f"{PACKAGE}.{backend}"] <= {runs}, (backend, edges[f"{PACKAGE}.{backend}"])
    assert edges[f"{PACKAGE}.report"] <= {runs}, edges[f"{PACKAGE}.report"]
    # The planner over the backends, the command over the planner, never back up.
    assert {f"{PACKAGE}.local_backend", f"{PACKAGE}.ray_backend", runs} <= edges[f"{PACKAGE}.experiment"]
    assert f"{PACKAGE}.experiment" in edges[f"{PACKAGE}.sweep"]
    for name, targets in edges.items():
        assert f"{PACKAGE}.sweep" not in targets, f"{name} imports sweep, the command on top"


def literal(value):
    """A value that says something of its own: a literal string of a few characters or a
    literal collection (not an expression, a call, nor a number: 10 rounds and 10 stops are not
    one fact)."""
    try:
        v = ast.literal_eval(value)
    except (ValueError, TypeError, SyntaxError):
        return False
    if isinstance(v, str):
        return len(v) > 2
    return isinstance(v, (tuple, list, set, dict, bytes)) and len(v) > 0


def test_no_constant_defined_in_two_files():
    package = sorted(modules().values())
    tests = sorted(os.path.join(TESTS, f) for f in os.listdir(TESTS) if f.endswith(".py"))
    names, values = defaultdict(set), defaultdict(set)
    for path in package + tests:
        tree = ast.parse(open(path).read(), path)
        found = {}
        for node in tree.body:
            targets = node.targets if isinstance(node, ast.Assign) else []
            for t in targets:
                if isinstance(t, ast.Name) and re.fullmatch(r"_?[A-Z][A-Z0-9_]*", t.id):
                    found[t.id] = node.value
        rel = os.path.relpath(path, ROOT)
        for name, value in found.items():
            if path in package:  # a name of the package means one thing in it
                names[name].add(rel)
            # the same literal in another file, or the same name for the same expression or number
            values[ast.dump(value) if literal(value) else (name, ast.dump(value))].add(f"{rel}:{name}")
    twice = {n: sorted(f) for n, f in names.items() if len(f) > 1}
    assert not twice, f"constants defined in two files of the package: {twice}"
    same = [sorted(v) for v in values.values() if len({x.split(':')[0] for x in v}) > 1]
    assert not same, f"the same value defined in two files: {same}"
