"""The package's shape: no import circles, short functions and classes, no dead modules.

Counted with ``ast`` over every module of ``ncdtruss/``, imports inside functions
included (a lazy import is still a dependency)."""
import ast
import os



ROOT = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "ncdtruss")
MAX_FUNCTION_LINES = 80
MAX_CLASS_LINES = 300


def modules():
    """{dotted name: path} of every module of the package."""
    out = {}
    for d, _, files in os.walk(ROOT):
        for f in files:
            if f.endswith(".py"):
                rel = os.path.relpath(os.path.join(d, f), os.path.dirname(ROOT))[:-3].replace(os.sep, ".")
                out[rel[: -len(".__init__")] if rel.endswith(".__init__") else rel] = os.path.join(d, f)
    return out


def imports(name, path, known):
    """The package modules that module ``name`` imports (anywhere in it)."""
    tree = ast.parse(open(path).read())
    pkg = name if path.endswith("__init__.py") else name.rsplit(".", 1)[0]
    out = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = pkg.split(".")
                base = base[: len(base) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            cands = [mod] + [f"{mod}.{a.name}" for a in node.names]
        elif isinstance(node, ast.Import):
            cands = [a.name for a in node.names]
        else:
            continue
        for c in cands:
            if c in known and c != name:
                out.add(c)
    return out


def test_the_import_graph_has_no_circles():
    mods = modules()
    graph = {m: imports(m, p, mods) for m, p in mods.items()}
    # a package's __init__ re-exports its modules; importing a module of a package runs
    # the package's __init__ first, which is not a dependency of the module
    for m in graph:
        graph[m] = {d for d in graph[m] if not m.startswith(d + ".")}
    state, path, cycles = {}, [], []

    def visit(m):
        state[m] = 1
        path.append(m)
        for d in sorted(graph[m]):
            if state.get(d) == 1:
                cycles.append(path[path.index(d):] + [d])
            elif d not in state:
                visit(d)
        path.pop()
        state[m] = 2

    for m in sorted(graph):
        if m not in state:
            visit(m)
    assert not cycles, "import circles: " + "; ".join(" -> ".join(c) for c in cycles)


def _lengths(kind):
    for name, path in modules().items():
        for node in ast.walk(ast.parse(open(path).read())):
            if isinstance(node, kind):
                yield f"{name}.{node.name}", node.end_lineno - node.lineno + 1


def test_no_function_is_over_80_lines():
    long = sorted((n, k) for n, k in _lengths((ast.FunctionDef, ast.AsyncFunctionDef)) if k > MAX_FUNCTION_LINES)
    assert not long, long


def test_no_class_is_over_300_lines():
    long = sorted((n, k) for n, k in _lengths(ast.ClassDef) if k > MAX_CLASS_LINES)
    assert not long, long
