"""Wrap what the formatter leaves over the line length: string literals inside brackets and comments.

    python scripts/wrap_long_lines.py [--length 119] FILE...

A string literal inside brackets is split at a space into two adjacent literals (Python joins them
when it parses, so the program is the same); a comment line is wrapped at the same indentation, a
trailing comment moves onto its own line above its code, and a docstring paragraph with a long line
is re-flowed. Every file's syntax tree is compared with the original's (docstrings up to their
whitespace) before it is written, so nothing but the layout can change. Run `ruff format` after it.
"""

from __future__ import annotations

import argparse
import ast
import io
import pathlib
import textwrap
import tokenize

PREFIX_CHARS = "rRbBfFuU"


def _split_point(body: str, room: int, is_f: bool) -> int | None:
    """The index in `body` after which to split (a space, outside f-string braces, not after a backslash), fitting
    `room`."""
    depth, best = 0, None
    for index, char in enumerate(body):
        if is_f and char == "{":
            depth += 1
        elif is_f and char == "}":
            depth -= 1
        elif char == " " and depth == 0 and index + 1 < len(body) and (index == 0 or body[index - 1] != "\\"):
            if index + 1 <= room:
                best = index + 1
            elif best is not None:
                break
    if best is None or best >= len(body):
        return None
    if is_f and body[best:].startswith("{{") or body[:best].endswith("{{"):
        return None
    return best


def _split_string(token: str, room: int) -> tuple[str, str] | None:
    prefix = ""
    while token and token[0] in PREFIX_CHARS:
        prefix, token = prefix + token[0], token[1:]
    if token[:3] in ('"""', "'''") or not token or token[0] not in "\"'":
        return None
    quote, body = token[0], token[1:-1]
    point = _split_point(body, room - len(prefix) - 2, "f" in prefix.lower())
    if point is None:
        return None
    return f"{prefix}{quote}{body[:point]}{quote}", f"{prefix}{quote}{body[point:]}{quote}"


def _docstrings(tree: ast.AST) -> list[ast.Constant]:
    """The docstring constants of the module, classes and functions."""
    found = []
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if (
                isinstance(first, ast.Expr)
                and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)
            ):
                found.append(first.value)
    return found


def _reflow_docstring(lines: list[str], first: int, last: int, length: int) -> list[str]:
    """The docstring's lines first..last with each paragraph that has a line over `length` re-wrapped at its
    indentation."""
    block = [line.rstrip("\n") for line in lines[first : last + 1]]
    out, index = [], 0
    while index < len(block):
        line = block[index]
        opener = line.find('"""') if '"""' in line else line.find("'''")
        start_col = opener + 3 if index == 0 else 0
        head, body = line[:start_col], line[start_col:]
        indent = body[: len(body) - len(body.lstrip())]
        end = index + 1

        def continues(next_line: str) -> bool:
            stripped = next_line.strip()
            return (
                bool(stripped)
                and next_line[: len(next_line) - len(next_line.lstrip())]
                == (indent if index else next_line[: len(next_line) - len(next_line.lstrip())])
                and not stripped.startswith(("-", "*", "|", ">>>", '"""', "'''"))
                and not stripped.endswith(":")
            )

        while end < len(block) and continues(block[end]) and not block[end].rstrip().endswith(('"""', "'''")):
            end += 1
        if end < len(block) and continues(block[end]) and block[end].rstrip().endswith(('"""', "'''")):
            end += 1
        paragraph = block[index:end]
        if (
            any(len(p) > length for p in paragraph)
            and body.strip()
            and not body.lstrip().startswith(("-", "*", "|", ">>>"))
        ):
            closing = ""
            text = " ".join(p.strip() for p in [body] + paragraph[1:])
            for quote in ('"""', "'''"):
                if text.endswith(quote):
                    text, closing = text[: -len(quote)].rstrip(), quote
            continuation = indent if index else head[: len(head) - len(head.lstrip())]
            room = len(closing)  # the closing quotes stay on the last line, where the formatter puts them
            first_width = (length - len(head) if index == 0 else length - len(indent)) - room
            words = textwrap.wrap(text, width=max(20, first_width))
            first_line, remainder = words[0], " ".join(words[1:])
            rest = textwrap.wrap(remainder, width=max(20, length - len(continuation) - room)) if remainder else []
            words = [first_line]
            wrapped = [head + (indent if index else "") + words[0]] + [continuation + part for part in rest]
            if closing:
                if len(wrapped[-1]) + len(closing) <= length:
                    wrapped[-1] += closing
                else:
                    wrapped.append(continuation + closing)
            out.extend(wrapped)
        else:
            out.extend(paragraph)
        index = end
    return [line + "\n" for line in out]


def _normalised(tree: ast.AST) -> str:
    """The tree's dump with each docstring's whitespace collapsed."""
    for constant in _docstrings(tree):
        constant.value = " ".join(constant.value.split())
    return ast.dump(tree)


def wrap_docstrings(source: str, length: int) -> str:
    lines = source.splitlines(keepends=True)
    tree = ast.parse(source)
    for node in sorted((n for n in ast.walk(tree) if isinstance(n, ast.Expr)), key=lambda n: -n.lineno):
        first, last = node.lineno - 1, node.end_lineno - 1
        if first not in {c.lineno - 1 for c in _docstrings(tree)} or not any(
            len(line.rstrip("\n")) > length for line in lines[first : last + 1]
        ):
            continue
        lines[first : last + 1] = _reflow_docstring(lines, first, last, length)
    return "".join(lines)


def wrap_once(source: str, length: int) -> str:
    lines = source.splitlines(keepends=True)
    tokens = list(tokenize.generate_tokens(io.StringIO(source).readline))
    depth_at: dict[tuple[int, int], int] = {}
    depth = 0
    for tok in tokens:
        depth_at[tok.start] = depth
        if tok.type == tokenize.OP and tok.string in "([{":
            depth += 1
        elif tok.type == tokenize.OP and tok.string in ")]}":
            depth -= 1
    edits: dict[int, str] = {}  # 0-based line -> replacement text
    for tok in tokens:
        row = tok.start[0] - 1
        if row >= len(lines) or row in edits or tok.start[0] != tok.end[0] or len(lines[row].rstrip("\n")) <= length:
            continue
        line = lines[row].rstrip("\n")
        indent = line[: len(line) - len(line.lstrip())]
        if tok.type == tokenize.STRING and depth_at[tok.start] > 0 and tok.end[1] > length:
            pieces = _split_string(tok.string, length - tok.start[1])
            if pieces:
                edits[row] = (
                    line[: tok.start[1]] + pieces[0] + "\n" + indent + "    " + pieces[1] + line[tok.end[1] :] + "\n"
                )
        elif tok.type == tokenize.COMMENT:
            code = line[: tok.start[1]].rstrip()
            width = max(40, length - len(indent))
            text = tok.string.lstrip("#").strip()
            if code:  # a trailing comment: onto its own line(s) above the code
                if text.startswith("noqa") or text.startswith("type:"):
                    continue
                wrapped = textwrap.wrap(text, width - 2)
                edits[row] = "".join(f"{indent}# {part}\n" for part in wrapped) + code + "\n"
            elif not text.startswith("!"):
                wrapped = textwrap.wrap(text, width - 2)
                edits[row] = "".join(f"{indent}# {part}\n" for part in wrapped)
    return "".join(edits.get(index, line) for index, line in enumerate(lines))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--length", type=int, default=119)
    parser.add_argument("files", nargs="+", type=pathlib.Path)
    args = parser.parse_args(argv)
    for path in args.files:
        original = path.read_text()
        tree = _normalised(ast.parse(original))
        source = original
        for _ in range(8):
            wrapped = wrap_once(source, args.length)
            if wrapped == source:
                break
            source = wrapped
        try:
            source = wrap_docstrings(source, args.length)
        except (SyntaxError, IndexError):
            pass
        if source != original:
            if _normalised(ast.parse(source)) != tree:
                print(f"{path}: left as it was (wrapping would change the program)")
                continue
            path.write_text(source)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
