"""Code fingerprints: which library code decides an artefact, hashed so that only a change of code counts.

The fingerprint of an entry module is the set of ``graspsr_lib`` modules it imports, transitively
(imports anywhere in a module count, including those inside functions; importing ``a.b.c`` also runs
``a/__init__.py`` and ``a/b/__init__.py``, so those count too), each hashed as its abstract syntax tree with
docstrings removed. Comments, blank lines, formatting and docstrings therefore change no fingerprint; any
change of an expression, a default or an import does.

No hand-bumped version numbers: the code is the version.
"""
from __future__ import annotations

import ast
import hashlib
from collections.abc import Iterable
from functools import lru_cache
from pathlib import Path

PACKAGE = "graspsr_lib"
PACKAGE_ROOT: Path = Path(__file__).resolve().parent.parent


def module_path(module: str, root: Path = PACKAGE_ROOT) -> Path | None:
    """The source file of ``graspsr_lib`` module ``module`` (``a.b`` -> ``a/b.py`` or ``a/b/__init__.py``)."""
    if module != PACKAGE and not module.startswith(PACKAGE + "."):
        return None
    parts = module.split(".")[1:]
    base = root.joinpath(*parts) if parts else root
    if base.with_suffix(".py").is_file() and parts:
        return base.with_suffix(".py")
    if (base / "__init__.py").is_file():
        return base / "__init__.py"
    return None


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = node.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant) \
                    and isinstance(body[0].value.value, str):
                node.body = body[1:] or [ast.Pass()]
    return tree


@lru_cache(maxsize=None)
def _parsed(path: str, mtime_ns: int, size: int) -> tuple[str, tuple[str, ...]]:
    """(sha256 of the docstring-free AST dump, imported module names) of one source file."""
    source = Path(path).read_text(encoding="utf-8")
    tree = ast.parse(source, filename=path)
    imported = _imports(tree, Path(path))
    dump = ast.dump(_strip_docstrings(tree), annotate_fields=True, include_attributes=False)
    return hashlib.sha256(dump.encode("utf-8")).hexdigest(), tuple(sorted(imported))


def _module_name(path: Path, root: Path = PACKAGE_ROOT) -> str:
    relative = path.resolve().relative_to(root.parent).with_suffix("")
    parts = list(relative.parts)
    if parts[-1] == "__init__":
        parts = parts[:-1]
    return ".".join(parts)


def _imports(tree: ast.AST, path: Path) -> set[str]:
    """Every ``graspsr_lib`` module that ``tree`` (the source of ``path``) may import."""
    own = _module_name(path)
    package = own if path.name == "__init__.py" else own.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                anchor = package.split(".")
                anchor = anchor[: len(anchor) - (node.level - 1)] if node.level > 1 else anchor
                base = ".".join(anchor + ([node.module] if node.module else []))
            else:
                base = node.module or ""
            found.add(base)
            # ``from a.b import c``: c may be a submodule.
            found.update(f"{base}.{alias.name}" for alias in node.names if alias.name != "*")
    closure: set[str] = set()
    for name in found:
        if not (name == PACKAGE or name.startswith(PACKAGE + ".")):
            continue
        parts = name.split(".")
        for i in range(1, len(parts) + 1):
            prefix = ".".join(parts[:i])
            if module_path(prefix) is not None:
                closure.add(prefix)
    return closure


def _module_record(module: str) -> tuple[str, tuple[str, ...]]:
    path = module_path(module)
    if path is None:
        raise ModuleNotFoundError(f"code fingerprint: {module!r} is not a module of {PACKAGE} "
                                  f"(no file under {PACKAGE_ROOT})")
    stat = path.stat()
    return _parsed(str(path), stat.st_mtime_ns, stat.st_size)


def import_closure(entries: Iterable[str]) -> list[str]:
    """The ``graspsr_lib`` modules that importing ``entries`` runs, sorted (entries and parents included)."""
    pending = list(entries)
    seen: set[str] = set()
    while pending:
        module = pending.pop()
        if module in seen:
            continue
        seen.add(module)
        parts = module.split(".")
        pending.extend(".".join(parts[:i]) for i in range(1, len(parts)))
        pending.extend(_module_record(module)[1])
    return sorted(seen)


def code_fingerprint(entries: Iterable[str]) -> dict[str, str]:
    """``{module: sha256 of its docstring-free AST}`` over :func:`import_closure` of ``entries``.

    ``entries`` are module names (``"graspsr_lib.grasp.training"``): the modules holding the functions
    that produce an artefact.
    """
    return {module: _module_record(module)[0] for module in import_closure(entries)}


def entry_module(function: object) -> str:
    """The module name of a function or class (what :func:`code_fingerprint` takes as an entry)."""
    module = getattr(function, "__module__", None)
    if not isinstance(module, str) or module_path(module) is None:
        raise ValueError(f"{function!r} is not defined in a module of {PACKAGE}")
    return module
