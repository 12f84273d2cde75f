"""The machinery behind tests/test_architecture.py, kept apart from its rule table.

Every function takes the package root (``src/dfm2`` or a planted ``tmp_path/dfm2``)
so the tests can run it on small fake trees and prove it catches what it should.

What counts as an import of the tree (``collect_imports``), anywhere in a file
(module level, function bodies, class bodies, ``try``/``except``, ``if`` blocks):

- ``import dfm2.x.y`` and ``import dfm2.x as z``;
- ``from dfm2.x import y``, ``from dfm2 import sim``, ``from dfm2.x import *``;
- relative imports at any level, resolved against the importing module's package
  (a package's ``__init__.py`` is its package itself, so ``from . import x`` in
  ``dfm2/a/__init__.py`` means ``dfm2.a.x``);
- ``importlib.import_module("dfm2.x")`` / ``import_module(...)`` under any alias,
  relative ones with a literal ``package=`` or ``__package__`` / ``__name__``, and
  ``__import__("dfm2.x", fromlist=[...], level=...)``; an f-string argument counts
  by its literal prefix (``f"dfm2.sim.{name}"`` imports from ``dfm2.sim``);
- a string literal that is nothing but a dotted name inside the tree
  (``("dfm2.sim.cli", "register")`` in a registry table): it names a module that is
  imported by a variable later, so it counts for the layer rules (``how="string"``),
  never for cycles (what is imported from a variable, and when, is unknown here).

Each import has a ``name`` and a ``target``. ``name`` is what the code names, fully
qualified (``from dfm2.monitor.buffer import Frame`` → ``dfm2.monitor.buffer.Frame``);
the layer rules match it by dotted prefix. ``target`` is the module file it loads:
``from pkg import name`` loads ``pkg.name`` when that is a module or package of the
tree, else ``pkg`` itself (its ``__init__``, where the name must already be bound);
``import a.b.c`` loads the longest prefix that exists.

``if TYPE_CHECKING:`` bodies (and the ``else`` of ``if not TYPE_CHECKING:``) are
``runtime=False``: they count for the layer rules (a type import is still a
dependency on the package), not for cycles (they never execute). Imports inside a
function are ``lazy=True`` and count as runtime: a lazy import only postpones a cycle.

The cycle graph (``import_graph``): one node per module file, an edge for every
runtime import to its ``target``, and (``package_inits=True``) an edge to every
package whose ``__init__`` the import runs first: importing ``dfm2.b.m`` from
``dfm2.a.x`` executes ``dfm2/b/__init__.py`` if it has not run yet, and whatever
that imports. A package the importer itself lives in is already initialising when
the importer runs, so there is no such edge to it: ``dfm2/a/__init__.py``
re-exporting ``dfm2.a.x`` while ``a/x.py`` imports its sibling ``dfm2.a.y`` (by
module path or ``from dfm2.a import y`` with ``y`` a module) is no cycle. But
``a/x.py`` doing ``from dfm2.a import Name`` (a name the ``__init__`` binds,
possibly after importing ``x``) is an edge ``dfm2.a.x → dfm2.a`` and with the
re-export a cycle, and it is reported: it works or fails with import order.
A module importing itself is not a cycle between files and is left out.
"""

from __future__ import annotations

import ast
import importlib.util
import io
import re
import tokenize
from collections import deque
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Import:
    """One import of a module of the tree, as written in one file."""

    importer: str  # dotted module name of the importing file (``__init__`` = its package)
    name: str  # what the code names, fully qualified
    target: str  # the module (file) it loads
    line: int
    how: str  # import, from, import_module, __import__, string (+ " lazy" / " TYPE_CHECKING")
    runtime: bool  # False under TYPE_CHECKING and for bare module-name strings
    lazy: bool = False  # inside a function body

    def __str__(self) -> str:
        return f"{self.importer}:{self.line} → {self.name} ({self.how})"


@dataclass(frozen=True)
class Tree:
    """The modules of one package root: dotted name → file."""

    root: Path
    modules: Mapping[str, Path]
    namespaces: frozenset[str] = field(default_factory=frozenset)  # dirs without __init__

    @property
    def top(self) -> str:
        return self.root.name

    def exists(self, name: str) -> bool:
        """Whether ``name`` is a module or package of the tree."""
        return name in self.modules or name in self.namespaces

    def existing_prefix(self, name: str) -> str:
        """The longest dotted prefix of ``name`` that is a module of the tree (else ``name``)."""
        parts = name.split(".")
        for n in range(len(parts), 0, -1):
            if ".".join(parts[:n]) in self.modules:
                return ".".join(parts[:n])
        return name

    def is_package(self, module: str) -> bool:
        return self.modules[module].name == "__init__.py"


def within(name: str, prefix: str) -> bool:
    """``name`` is ``prefix`` or lies under it (dotted, so ``dfm2.simx`` is not in ``dfm2.sim``)."""
    return name == prefix or name.startswith(prefix + ".")


def scan_tree(root: Path) -> Tree:
    """Every ``*.py`` under ``root`` (a package directory such as ``src/dfm2``)."""
    modules: dict[str, Path] = {}
    namespaces: set[str] = set()
    for path in sorted(root.rglob("*.py")):
        parts = list(path.relative_to(root.parent).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts.pop()
        modules[".".join(parts)] = path
        for n in range(1, len(parts)):
            namespaces.add(".".join(parts[:n]))
    return Tree(root, modules, frozenset(namespaces - modules.keys()))


def _is_type_checking(test: ast.expr) -> bool:
    if isinstance(test, ast.Name):
        return test.id == "TYPE_CHECKING"
    if isinstance(test, ast.Attribute):
        return test.attr == "TYPE_CHECKING"
    if isinstance(test, ast.BoolOp) and isinstance(test.op, ast.And):
        return any(_is_type_checking(v) for v in test.values)
    return False


def _str_literal(node: ast.expr | None) -> tuple[str, bool] | None:
    """(text, exact) of a string literal; an f-string gives its literal prefix, exact=False."""
    if isinstance(node, ast.Constant) and isinstance(node.value, str):
        return node.value, True
    if isinstance(node, ast.JoinedStr) and node.values:
        first = node.values[0]
        if isinstance(first, ast.Constant) and isinstance(first.value, str):
            return first.value, False
    return None


class _Collector(ast.NodeVisitor):
    def __init__(self, tree: Tree, module: str) -> None:
        self.tree = tree
        self.module = module
        self.package = module if tree.is_package(module) else module.rpartition(".")[0]
        self.found: list[Import] = []
        self.problems: list[str] = []
        self.lazy = 0
        self.type_only = False
        self.consumed: set[int] = set()  # string constants already read as import arguments
        self.dotted = re.compile(rf"{re.escape(tree.top)}(\.[A-Za-z_]\w*)+")
        self.import_module_names = {"import_module"}
        self.dunder_import_names = {"__import__"}

    # context -------------------------------------------------------------------------
    def _function(self, node: ast.FunctionDef | ast.AsyncFunctionDef | ast.Lambda) -> None:
        # decorators and defaults run where the function is defined; the body runs later
        outer: list[ast.AST] = [node.args]
        if not isinstance(node, ast.Lambda):
            outer += [*node.decorator_list, *([node.returns] if node.returns else [])]
        for child in outer:
            self.visit(child)
        self.lazy += 1
        for child in node.body if isinstance(node.body, list) else [node.body]:
            self.visit(child)
        self.lazy -= 1

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self._function(node)

    def visit_AsyncFunctionDef(self, node: ast.AsyncFunctionDef) -> None:
        self._function(node)

    def visit_Lambda(self, node: ast.Lambda) -> None:
        self._function(node)

    def visit_If(self, node: ast.If) -> None:
        self.visit(node.test)
        test = node.test
        body_tc = _is_type_checking(test)
        negated = isinstance(test, ast.UnaryOp) and isinstance(test.op, ast.Not)
        else_tc = isinstance(test, ast.UnaryOp) and negated and _is_type_checking(test.operand)
        for block, type_only in ((node.body, body_tc), (node.orelse, else_tc)):
            saved = self.type_only
            self.type_only = saved or type_only
            for child in block:
                self.visit(child)
            self.type_only = saved

    # recording -----------------------------------------------------------------------
    def _add(self, name: str, target: str, line: int, how: str, *, runtime: bool = True) -> None:
        if not within(name, self.tree.top):
            return
        runtime = runtime and not self.type_only
        how += " lazy" if self.lazy else ""
        how += " TYPE_CHECKING" if self.type_only else ""
        self.found.append(Import(self.module, name, target, line, how, runtime, bool(self.lazy)))

    def _from(self, base: str, names: Iterable[str], line: int, how: str) -> None:
        for n in names:
            if n == "*":
                self._add(base, self.tree.existing_prefix(base), line, how)
                continue
            qual = f"{base}.{n}"
            target = qual if self.tree.exists(qual) else self.tree.existing_prefix(base)
            self._add(qual, target, line, how)

    def _resolve(self, name: str, package: str | None, line: int) -> str | None:
        if not name.startswith("."):
            return name
        if package is None:
            self.problems.append(f"{self.module}:{line}: relative {name!r} without a package")
            return None
        try:
            return importlib.util.resolve_name(name, package)
        except ImportError:
            self.problems.append(f"{self.module}:{line}: {name!r} goes above {package!r}")
            return None

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self._add(alias.name, self.tree.existing_prefix(alias.name), node.lineno, "import")

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        if node.module in ("importlib", "builtins"):
            for alias in node.names:
                if alias.name == "import_module":
                    self.import_module_names.add(alias.asname or alias.name)
                if alias.name == "__import__":
                    self.dunder_import_names.add(alias.asname or alias.name)
        dots = "." * node.level
        base = self._resolve(dots + (node.module or ""), self.package, node.lineno)
        if base is not None:
            how = "from" if not node.level else f"from {dots}{node.module or ''}"
            self._from(base, (a.name for a in node.names), node.lineno, how)

    def _package_arg(self, node: ast.expr | None) -> str | None:
        self.consumed.add(id(node))
        if isinstance(node, ast.Name) and node.id == "__package__":
            return self.package
        if isinstance(node, ast.Name) and node.id == "__name__":
            return self.module
        lit = _str_literal(node)
        return lit[0] if lit and lit[1] else None

    def _arg(self, node: ast.Call, index: int, keyword: str) -> ast.expr | None:
        if len(node.args) > index:
            return node.args[index]
        return next((k.value for k in node.keywords if k.arg == keyword), None)

    def _literal_name(self, arg: ast.expr | None) -> str | None:
        lit = _str_literal(arg)
        if lit is None:
            return None
        self.consumed.add(id(arg))
        text, exact = lit
        return text if exact else text.rpartition(".")[0] or None

    def visit_Call(self, node: ast.Call) -> None:
        func = node.func
        fname = func.id if isinstance(func, ast.Name) else None
        fattr = func.attr if isinstance(func, ast.Attribute) else None
        if fname in self.import_module_names or fattr == "import_module":
            name = self._literal_name(self._arg(node, 0, "name"))
            package = self._package_arg(self._arg(node, 1, "package"))
            resolved = self._resolve(name, package, node.lineno) if name else None
            if resolved:
                how = "import_module" if name == resolved else f"import_module {name!r}"
                self._add(resolved, self.tree.existing_prefix(resolved), node.lineno, how)
        elif fname in self.dunder_import_names or fattr == "__import__":
            name = self._literal_name(self._arg(node, 0, "name"))
            level_node = self._arg(node, 4, "level")
            level = level_node.value if isinstance(level_node, ast.Constant) else 0
            if name is not None and isinstance(level, int):
                resolved = self._resolve("." * level + name, self.package, node.lineno)
                if resolved:
                    self._add(
                        resolved, self.tree.existing_prefix(resolved), node.lineno, "__import__"
                    )
                    fromlist = self._arg(node, 3, "fromlist")
                    if isinstance(fromlist, ast.List | ast.Tuple):
                        names = [_str_literal(e) for e in fromlist.elts]
                        self._from(resolved, (n[0] for n in names if n), node.lineno, "__import__")
        self.generic_visit(node)

    def visit_Constant(self, node: ast.Constant) -> None:
        if id(node) in self.consumed or not isinstance(node.value, str):
            return
        if self.dotted.fullmatch(node.value):
            target = self.tree.existing_prefix(node.value)
            self._add(node.value, target, node.lineno, "string", runtime=False)

    def visit_JoinedStr(self, node: ast.JoinedStr) -> None:
        if id(node) in self.consumed:
            return
        lit = _str_literal(node)
        if lit and (m := self.dotted.match(lit[0])) and lit[0][m.end() : m.end() + 1] == ".":
            prefix = m.group(0)
            target = self.tree.existing_prefix(prefix)
            self._add(prefix, target, node.lineno, "string", runtime=False)
        self.generic_visit(node)


def collect_imports(tree: Tree) -> tuple[list[Import], list[str]]:
    """Every import of the tree by a module of the tree, and the imports it could not resolve."""
    found: list[Import] = []
    problems: list[str] = []
    for module, path in tree.modules.items():
        collector = _Collector(tree, module)
        collector.visit(ast.parse(path.read_text(), filename=str(path)))
        found += collector.found
        problems += collector.problems
    return found, problems


# layer rules ---------------------------------------------------------------------------
def forbidden_imports(
    imports: Iterable[Import], source: str, forbidden: Sequence[str]
) -> list[Import]:
    """Imports by ``source`` (a package or module, with everything under it) of ``forbidden``."""
    return [
        i
        for i in imports
        if within(i.importer, source) and any(within(i.name, f) for f in forbidden)
    ]


def unlisted_imports(
    imports: Iterable[Import], source: str, allowed: Sequence[str]
) -> list[Import]:
    """Imports of the tree by ``source`` that fall outside ``allowed`` (and outside ``source``)."""
    return [
        i
        for i in imports
        if within(i.importer, source) and not any(within(i.name, a) for a in (source, *allowed))
    ]


# cycles --------------------------------------------------------------------------------
@dataclass(frozen=True)
class Edge:
    """Why an importer depends on ``module``: the import, and whether via a package ``__init__``."""

    imp: Import
    module: str
    via_init: bool

    def label(self) -> str:
        init = f" [__init__ of {self.module}, for {self.imp.name}]" if self.via_init else ""
        return f"{self.imp.importer}:{self.imp.line}{init}"


Graph = dict[str, dict[str, list[Edge]]]


def import_graph(tree: Tree, imports: Iterable[Import], *, package_inits: bool = True) -> Graph:
    """Module → module it loads at run time → the imports that make it so."""
    graph: Graph = {m: {} for m in tree.modules}
    for imp in imports:
        if not imp.runtime:
            continue
        target = tree.existing_prefix(imp.target)
        loads = [(target, False)] if target in tree.modules else []
        if package_inits:
            parts = target.split(".")
            for n in range(1, len(parts)):
                pkg = ".".join(parts[:n])
                if pkg in tree.modules and pkg != target and not within(imp.importer, pkg):
                    loads.append((pkg, True))
        for module, via_init in loads:
            if module != imp.importer:
                graph[imp.importer].setdefault(module, []).append(Edge(imp, module, via_init))
    return graph


def strongly_connected(graph: Mapping[str, Iterable[str]]) -> list[list[str]]:
    """Tarjan's strongly connected components (iterative), each sorted; singletons included."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    out: list[list[str]] = []
    for start in sorted(graph):
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, children = work[-1]
            child = next(children, None)
            if child is not None:
                if child not in index:
                    index[child] = low[child] = len(index)
                    stack.append(child)
                    on_stack.add(child)
                    work.append((child, iter(sorted(graph.get(child, ())))))
                elif child in on_stack:
                    low[node] = min(low[node], index[child])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                comp = []
                while True:
                    top = stack.pop()
                    on_stack.discard(top)
                    comp.append(top)
                    if top == node:
                        break
                out.append(sorted(comp))
    return sorted(out)


def _shortest_path(
    graph: Mapping[str, Iterable[str]], src: str, dst: str, keep: set[str]
) -> list[str]:
    seen = {src: src}
    queue = deque([src])
    while queue:
        node = queue.popleft()
        if node == dst:
            path = [node]
            while path[-1] != src:
                path.append(seen[path[-1]])
            return path[::-1]
        for nxt in sorted(graph[node]):
            if nxt in keep and nxt not in seen:
                seen[nxt] = node
                queue.append(nxt)
    raise AssertionError(f"{dst} unreachable from {src} inside its component")


def find_cycles(graph: Graph) -> list[tuple[str, ...]]:
    """Import cycles between files: for every edge inside a strongly connected component,
    the shortest cycle through it, as a chain of modules starting at its smallest one
    (the chain closes back to its first module). Sorted, without repeats."""
    cycles: set[tuple[str, ...]] = set()
    for comp in strongly_connected(graph):
        keep = set(comp)
        if len(comp) < 2:
            continue
        for u in comp:
            for v in graph[u]:
                if v in keep:
                    chain = [u, *_shortest_path(graph, v, u, keep)[:-1]]
                    k = chain.index(min(chain))
                    cycles.add(tuple(chain[k:] + chain[:k]))
    return sorted(cycles, key=lambda c: (len(c), c))


def describe_cycle(graph: Graph, cycle: Sequence[str]) -> str:
    """``a:12 → b:40 → a``: each step names the line of the import that makes it."""
    steps = []
    for u, v in zip(cycle, [*cycle[1:], cycle[0]], strict=True):
        edge = min(graph[u][v], key=lambda e: (e.via_init, not e.imp.lazy, e.imp.line))
        lazy = " (lazy)" if edge.imp.lazy else ""
        steps.append(edge.label() + lazy)
    return " → ".join([*steps, cycle[0]])


# formatting escapes and size -------------------------------------------------------------
FORMAT_ESCAPE = re.compile(r"\bfmt:\s*(?:skip|off)\b|\byapf:\s*disable\b")


def formatting_escapes(root: Path) -> list[str]:
    """``dfm2/x.py:12`` for every comment that switches the formatter off (``# fmt: skip``,
    ``# fmt: off``, ``# yapf: disable``, which ruff format honours too)."""
    hits: list[str] = []
    for path in sorted(root.rglob("*.py")):
        text = path.read_text()
        rel = path.relative_to(root.parent).as_posix()
        try:
            comments = [
                (tok.start[0], tok.string)
                for tok in tokenize.generate_tokens(io.StringIO(text).readline)
                if tok.type == tokenize.COMMENT
            ]
        except (tokenize.TokenError, SyntaxError):
            comments = list(enumerate(text.splitlines(), start=1))
        hits += [f"{rel}:{line}" for line, c in comments if FORMAT_ESCAPE.search(c)]
    return hits


def long_modules(root: Path, max_lines: int) -> dict[str, int]:
    """``dfm2/x.py`` → its line count, for the modules longer than ``max_lines``."""
    return {
        p.relative_to(root.parent).as_posix(): n
        for p in sorted(root.rglob("*.py"))
        if (n := len(p.read_text().splitlines())) > max_lines
    }


def _nodes_outside(tree: Tree, allowed: Iterable[str]) -> Iterator[tuple[str, ast.AST]]:
    """(``dfm2/x.py``, node) for every AST node of every module outside the ``allowed``
    packages, module by module in name order."""
    ok = tuple(allowed)
    for module, path in sorted(tree.modules.items()):
        if any(within(module, a) for a in ok):
            continue
        rel = path.relative_to(tree.root.parent).as_posix()
        for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
            yield rel, node


def truth_reads(
    tree: Tree, attributes: Iterable[str], symbols: Iterable[str], allowed: Iterable[str]
) -> list[str]:
    """``dfm2/x.py:12 .label_names`` for every use of simulator truth outside the
    ``allowed`` packages: one of ``attributes`` read or written (``frame.labels``),
    passed as a keyword (``f(label_names=…)``) or named in a string
    (``getattr(x, "scene_truth")``), or one of ``symbols`` (classes, functions) named."""
    wanted, bare = frozenset(attributes), frozenset(symbols)
    hits: list[str] = []
    for rel, node in _nodes_outside(tree, allowed):
        found = None
        if isinstance(node, ast.Attribute) and node.attr in wanted:
            found = f".{node.attr}"
        elif isinstance(node, ast.keyword) and node.arg in wanted:
            found = f"{node.arg}="
        elif isinstance(node, ast.Name) and node.id in bare:
            found = node.id
        elif isinstance(node, ast.alias) and node.name.rsplit(".", 1)[-1] in bare:
            found = node.name
        elif isinstance(node, ast.Constant) and node.value in wanted:
            found = repr(node.value)
        if found is not None:
            hits.append(f"{rel}:{getattr(node, 'lineno', 0)} {found}")
    return sorted(set(hits), key=lambda h: (h.split(":")[0], int(h.split(":")[1].split()[0]), h))


def library_imports(tree: Tree, libraries: Iterable[str], allowed: Iterable[str]) -> list[str]:
    """``dfm2/x.py:12 rerun.blueprint`` for every import statement of one of the
    (outside) ``libraries`` — at the top, in a function, under ``TYPE_CHECKING`` — by a
    module outside the ``allowed`` packages. Absolute imports only: a relative one
    stays inside the tree."""
    libs = tuple(libraries)
    hits: list[str] = []
    for rel, node in _nodes_outside(tree, allowed):
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and not node.level and node.module:
            names = [node.module]
        else:
            continue
        hits += [f"{rel}:{node.lineno} {n}" for n in names if any(within(n, b) for b in libs)]
    return hits
