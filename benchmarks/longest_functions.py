"""The longest functions of a package, by line count (``def`` line to last line).

    python benchmarks/longest_functions.py [ROOT] [--top 10] [--no-docstrings]

``ROOT`` defaults to this checkout's ``torchrl_sosf/``; point it at another checkout's
package to compare (e.g. before and after a refactor). Methods are named
``module:Class.method``; nested functions count inside their parent and on their own.
"""

from __future__ import annotations

import argparse
import ast
from pathlib import Path


def longest_functions(root: Path, top: int = 10, docstrings: bool = True) -> list[tuple[int, str]]:
    """``[(lines, "module:qualified.name"), ...]``, longest first (``docstrings=False``:
    without the lines of each function's docstring).

    Examples:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> _ = (root / "m.py").write_text("def f():\\n    return 1\\n\\n\\nclass C:\\n"
        ...                              "    def g(self):\\n        x = 1\\n        return x\\n")
        >>> longest_functions(root)
        [(3, 'm:C.g'), (2, 'm:f')]
        >>> _ = (root / "m.py").write_text("def f():\\n    'Doc.'\\n    return 1\\n")
        >>> longest_functions(root), longest_functions(root, docstrings=False)
        ([(3, 'm:f')], [(2, 'm:f')])
    """
    found: list[tuple[int, str]] = []

    def visit(node: ast.AST, module: str, prefix: str) -> None:
        for child in ast.iter_child_nodes(node):
            if isinstance(child, (ast.FunctionDef, ast.AsyncFunctionDef)):
                name = f"{prefix}{child.name}"
                lines = (child.end_lineno or child.lineno) - child.lineno + 1
                doc = child.body[0]
                if isinstance(doc, ast.Expr) and isinstance(doc.value, ast.Constant):
                    if isinstance(doc.value.value, str) and not docstrings:
                        lines -= (doc.end_lineno or doc.lineno) - doc.lineno + 1
                found.append((lines, f"{module}:{name}"))
                visit(child, module, f"{name}.")
            elif isinstance(child, ast.ClassDef):
                visit(child, module, f"{prefix}{child.name}.")

    for path in sorted(root.rglob("*.py")):
        module = ".".join(path.relative_to(root).with_suffix("").parts)
        visit(ast.parse(path.read_text(), filename=str(path)), module, "")
    return sorted(found, key=lambda item: (-item[0], item[1]))[:top]


def main() -> None:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    default = Path(__file__).resolve().parents[1] / "torchrl_sosf"
    parser.add_argument("root", nargs="?", type=Path, default=default)
    parser.add_argument("--top", type=int, default=10)
    parser.add_argument(
        "--no-docstrings", action="store_true", help="leave each function's docstring out"
    )
    args = parser.parse_args()
    for lines, name in longest_functions(args.root, args.top, not args.no_docstrings):
        print(f"{lines:5d}  {name}")


if __name__ == "__main__":
    main()
