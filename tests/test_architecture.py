"""The one-way dependency rule of docs/architecture.md, over every import of every module of a3_jax
(absolute and relative, at module level and inside functions), and the doc's layout tree."""

import ast
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).parents[1]
BESIDE = ("envs", "models", "data", "train", "metaworld")  # beside the core: they may import it, it never imports them
MAY_IMPORT = {  # layer -> the layers its modules may import
    "core": {"core"},
    "beside": {"core", "beside"},
    "strategies": {"core", "beside", "strategies"},
    "eval": {"core", "beside", "strategies", "eval"},
    "face": {"core", "strategies"},  # a3_jax/__init__.py, and eval inside functions (lazy names)
    "cli": {"core", "beside", "strategies", "eval"},
}
LAZILY = {"face": {"eval"}}  # layers a layer may import only inside a function
MUJOCO = ("mujoco", "mujoco_mjx")  # imported only by envs


def modules() -> list[pathlib.Path]:
    return sorted(p for p in (ROOT / "a3_jax").rglob("*.py") if "__pycache__" not in p.parts)


def module_name(path: pathlib.Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def is_module(name: str) -> bool:
    path = ROOT.joinpath(*name.split("."))
    return path.with_suffix(".py").is_file() or path.is_dir()


def layer(name: str) -> str | None:
    """The layer of an importable name (`a3_jax.eval.rollout`, `a3_jax.A3Config`), None if third-party."""
    top, *rest = name.split(".")
    if top == "benchmarks":
        return "benchmarks"
    if top in MUJOCO:
        return "mujoco"
    if top != "a3_jax":
        return None
    if not rest or not is_module(f"a3_jax.{rest[0]}"):
        return "face"  # the package root, or a name it re-exports
    if rest[0] == "cli":
        return "cli"
    if rest[0] in ("strategies", "eval"):
        return rest[0]
    if rest[0] in BESIDE:
        return "beside"
    if (ROOT / "a3_jax" / rest[0]).is_dir():
        return "unclassified"
    return "core"


def imports(path: pathlib.Path):
    """(line, imported name, inside a function) for every import statement of the module."""
    tree = ast.parse(path.read_text(), str(path))
    package = module_name(path) if path.name == "__init__.py" else module_name(path).rpartition(".")[0]
    found = []

    def visit(node, in_function):
        for child in ast.iter_child_nodes(node):
            nested = in_function or isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef))
            if isinstance(child, ast.Import):
                found.extend((child.lineno, alias.name, in_function) for alias in child.names)
            elif isinstance(child, ast.ImportFrom):
                base = child.module or ""
                if child.level:
                    anchor = package.split(".")[: len(package.split(".")) - child.level + 1]
                    base = ".".join(anchor + ([child.module] if child.module else []))
                found.extend((child.lineno, f"{base}.{alias.name}", in_function) for alias in child.names)
            visit(child, nested)

    visit(tree, False)
    return found


def violations() -> list[str]:
    out = []
    for path in modules():
        name = module_name(path)
        rel = path.relative_to(ROOT)
        mine = layer(name)
        if mine == "unclassified":
            out.append(f"{rel}: its package is in no layer; classify it in docs/architecture.md and here")
            continue
        for line, target, in_function in imports(path):
            theirs = layer(target)
            if theirs is None or target == "a3_jax":  # third-party; the bare root, e.g. for __version__
                continue
            if theirs == "mujoco":
                ok = name == "a3_jax.envs" or name.startswith("a3_jax.envs.")
            else:
                ok = theirs in MAY_IMPORT[mine] or (in_function and theirs in LAZILY.get(mine, ()))
            if not ok:
                out.append(f"{rel}:{line}: {name} ({mine}) imports {target} ({theirs})")
    return out


def test_imports_follow_the_one_way_rule():
    found = violations()
    assert not found, "imports against docs/architecture.md:\n" + "\n".join(found)


def test_the_checker_sees_relative_and_function_level_imports(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    package = tmp_path / "a3_jax"
    (package / "eval").mkdir(parents=True)
    for name in ("__init__.py", "eval/__init__.py", "eval/run.py", "policy.py"):
        (package / name).write_text("")
    (package / "flow.py").write_text("import jax\nfrom . import policy\n\ndef f():\n    from .eval import run\n")
    assert imports(package / "flow.py") == [(1, "jax", False), (2, "a3_jax.policy", False),
                                            (5, "a3_jax.eval.run", True)]
    assert violations() == ["a3_jax/flow.py:5: a3_jax.flow (core) imports a3_jax.eval.run (eval)"]
    assert layer("a3_jax.A3Config") == "face" and layer("mujoco.mjx") == "mujoco" and layer("numpy") is None


def documented_modules() -> set[str]:
    """The .py paths of the layout tree in docs/architecture.md (two spaces a level, dirs end in /)."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    tree = re.search(r"## Layout\n.*?```\n(.*?)```", text, re.S).group(1)
    stack, found = [], set()
    for line in tree.splitlines():
        if not line.strip():
            continue
        entry = line.split()[0]
        depth = (len(line) - len(line.lstrip())) // 2
        del stack[depth:]
        if entry.endswith("/"):
            stack.append(entry.rstrip("/"))
        elif entry.endswith(".py"):
            found.add("/".join([*stack, entry]))
    return found


def test_the_layout_tree_lists_every_module():
    actual = {str(p.relative_to(ROOT)) for p in modules()}
    documented = documented_modules()
    assert not actual - documented, f"missing from docs/architecture.md: {sorted(actual - documented)}"
    assert not documented - actual, f"in docs/architecture.md but not in a3_jax/: {sorted(documented - actual)}"
