"""The shape of the two packages: modules per folder, the largest module and the largest function.

Run from a checkout's root (`python bench/house.py`); it reads the source, imports nothing.
"""

import ast
import sys
from collections import Counter
from pathlib import Path

PACKAGES = {"priorstore": Path("service/priorstore"), "actionpriors": Path("client/actionpriors")}


def _functions(tree: ast.AST) -> list[tuple[int, str]]:
    """(lines, qualified name) of every function and method, nested ones included."""
    found = []

    def visit(node: ast.AST, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, ast.FunctionDef | ast.AsyncFunctionDef):
                name = f"{prefix}{child.name}"
                found.append((child.end_lineno - child.lineno + 1, name))  # type: ignore[operator]
                visit(child, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, f"{prefix}{child.name}.")
            else:
                visit(child, prefix)

    visit(tree, "")
    return found


def report(name: str, root: Path) -> list[str]:
    modules = sorted(root.rglob("*.py"))
    per_folder = Counter(str(path.parent.relative_to(root)) for path in modules)
    largest_module = (0, "")
    largest_function = (0, "")
    for path in modules:
        source = path.read_text()
        where = str(path.relative_to(root))
        largest_module = max(largest_module, (len(source.splitlines()), where))
        for lines, function in _functions(ast.parse(source)):
            largest_function = max(largest_function, (lines, f"{where}:{function}"))
    lines = [f"{name}: {len(modules)} modules"]
    lines += [f"  {folder + '/':<16} {count}" for folder, count in sorted(per_folder.items())]
    lines.append(f"  largest module    {largest_module[1]} ({largest_module[0]} lines)")
    lines.append(f"  largest function  {largest_function[1]} ({largest_function[0]} lines)")
    return lines


def main() -> None:
    for name, root in PACKAGES.items():
        if not root.is_dir():
            sys.exit(f"no {root}: run from the checkout's root")
        print("\n".join(report(name, root)))


if __name__ == "__main__":
    main()
