#!/usr/bin/env python3
"""The repository's structural rules, checked (CI runs this from scripts/test.sh).

1. Data flows one way: no module of the library imports a module that imports it back,
   directly or through others. A module is one file of `src/` (`a/mod.rs` is `a`); an
   import is any path into another module (`use crate::x::y`, `crate::x::f()`, `super::`,
   or a child module named from its parent), outside `#[cfg(test)]` blocks, whose tests may
   read anything.
2. Nothing in the repository points at what a reader of it cannot open: the development
   machine's `../shared` folder, issue numbers of the tracker, or people.
3. No source file in `src/` is over LIMIT lines unless ARCHITECTURE.md names it with a
   reason.
4. Every repository path a tracked file names (`src/x/y.rs`, `docs/z.md`, `README.md`,
   with `{a,b}` expanded) exists in the repository: a comment or a doc never points at a
   file that was moved or removed. Placeholders (`X`, `NN`, `{k}`) are not paths.

Standard library only: it must run before any venv exists. Exit 1 with every violation
listed; `--graph` prints the module graph instead.
"""

import argparse
import pathlib
import re
import subprocess
import sys

ROOT = pathlib.Path(__file__).resolve().parents[2]  # scripts/ci/ -> the repository
SRC = ROOT / "src"
LIMIT = 800

def module_of(path: pathlib.Path) -> tuple:
    rel = path.relative_to(SRC).with_suffix("")
    parts = list(rel.parts)
    if parts[-1] in ("mod", "lib"):
        parts = parts[:-1]
    return tuple(parts)


def strip_comments_and_strings(text: str) -> str:
    text = re.sub(r"/\*.*?\*/", " ", text, flags=re.S)
    text = re.sub(r"//[^\n]*", " ", text)
    text = re.sub(r'r#*"(?:.|\n)*?"#*', '""', text)
    text = re.sub(r'"(?:\\.|[^"\\])*"', '""', text)
    return text


def strip_tests(text: str) -> str:
    """Drops `#[cfg(test)]` items: a test module, function or `use` may read anything."""
    out, i = [], 0
    for m in re.finditer(r"#\[cfg\(test\)\]", text):
        if m.start() < i:
            continue
        out.append(text[i : m.start()])
        j = m.end()
        # The item runs to its first `;` (a use) or to its matching closing brace.
        k = j
        while k < len(text) and text[k] not in "{;":
            k += 1
        if k < len(text) and text[k] == "{":
            depth = 0
            while k < len(text):
                if text[k] == "{":
                    depth += 1
                elif text[k] == "}":
                    depth -= 1
                    if depth == 0:
                        break
                k += 1
        i = k + 1
    out.append(text[i:])
    return "".join(out)


def use_paths(text: str):
    """Yields every path (as a list of segments) that a `use` item or an expression names."""
    # Expand `use a::{b, c::{d, e}}` into a::b, a::c::d, a::c::e; `x as y` names x.
    for m in re.finditer(r"\buse\s+([^;]+);", text):
        tree = re.sub(r"\s+as\s+\w+", "", m.group(1))
        yield from expand(re.sub(r"\s+", "", tree))
    for m in re.finditer(r"\b((?:crate|super|self)(?:::[A-Za-z_][A-Za-z0-9_]*)+)", text):
        # A path followed by `::{` is a use tree's head (expanded above), not a use of it.
        if text.startswith("::{", m.end()):
            continue
        yield m.group(1).split("::")


def expand(tree: str, prefix=()):
    if not tree:
        return
    if "{" in tree:
        head, _, rest = tree.partition("{")
        body = rest[: rest.rfind("}")]
        head_parts = tuple(p for p in head.split("::") if p)
        for item in split_top(body):
            yield from expand(item, prefix + head_parts)
        return
    yield list(prefix) + [p for p in tree.split("::") if p]


def split_top(body: str):
    depth, cur = 0, ""
    for ch in body:
        if ch == "{":
            depth += 1
        elif ch == "}":
            depth -= 1
        if ch == "," and depth == 0:
            yield cur
            cur = ""
        else:
            cur += ch
    if cur:
        yield cur


def resolve(path, here, modules):
    """The module a path lands in (its longest module prefix), or None if outside the crate."""
    if not path:
        return None
    head = path[0]
    if head == "crate":
        absolute = list(path[1:])
    elif head == "super":
        base = list(here)
        rest = list(path)
        while rest and rest[0] == "super":
            base = base[:-1]
            rest = rest[1:]
        absolute = base + rest
    elif head == "self":
        absolute = list(here) + list(path[1:])
    elif tuple(here) + (head,) in modules:
        absolute = list(here) + list(path)
    else:
        return None
    for n in range(len(absolute), -1, -1):
        cand = tuple(absolute[:n])
        if cand in modules:
            return cand
    return None


def graph():
    files = sorted(p for p in SRC.rglob("*.rs") if p.name != "main.rs" and "bin" not in p.parts)
    # The binary's own modules (declared from main.rs) are the CLI, not the library.
    lib_mods = {module_of(p): p for p in files}
    lib_mods = {m: p for m, p in lib_mods.items() if cli_module(p) is False}
    edges = {m: set() for m in lib_mods}
    for mod, path in lib_mods.items():
        text = strip_tests(strip_comments_and_strings(path.read_text()))
        for p in use_paths(text):
            target = resolve(p, mod, lib_mods)
            if target is not None and target != mod and target != ():
                edges[mod].add(target)
    return edges


_cli_files = None


def cli_module(path):
    """Whether `path` is a module of the binary (declared with `mod` from src/main.rs)."""
    global _cli_files
    if _cli_files is None:
        _cli_files = set()
        main = SRC / "main.rs"
        if main.exists():
            for m in re.finditer(r"^\s*(?:pub\s+)?mod\s+(\w+)\s*;", main.read_text(), re.M):
                for cand in (SRC / f"{m.group(1)}.rs", SRC / m.group(1)):
                    if cand.exists():
                        _cli_files.add(cand)
    return any(path == f or f in path.parents for f in _cli_files)


def cycles(edges):
    """Strongly connected components with more than one module (Tarjan)."""
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(edges[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    sys.setrecursionlimit(10000)
    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def name(mod):
    return "crate" if not mod else "::".join(mod)


def text_lines(files, extra_suffixes=()):
    """(file, line number, line) of every text file among `files` (repository paths) that
    these checks read: sources, docs, configs and scripts, this checker excepted."""
    me = pathlib.Path(__file__).resolve()
    suffixes = (".rs", ".md", ".toml", ".py", ".sh", ".wgsl", ".txt", "") + tuple(extra_suffixes)
    for rel in files:
        path = ROOT / rel
        if path.resolve() == me or not path.is_file() or path.suffix not in suffixes:
            continue
        try:
            text = path.read_text()
        except (UnicodeDecodeError, OSError):
            continue
        for n, line in enumerate(text.splitlines(), 1):
            yield rel, n, line


def forbidden_references():
    """Lines of tracked files that point outside the repository or at the tracker."""
    tracked = subprocess.run(
        ["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.split()
    rules = [
        (re.compile(r"\.\./shared|/work/shared"), "points at the development machine's ../shared"),
        (re.compile(r"\b[Ii]ssues?\s+#?\d+\b"), "cites the tracker's issue numbers"),
        (re.compile(r"\bthe lead\b|\bdesign card\b"), "points at people or papers outside the repository"),
        (re.compile(r"/work/main|/root/"), "names one machine's path"),
    ]
    bad = []
    for rel, n, line in text_lines(tracked, (".json",)):
        for rx, why in rules:
            if rx.search(line):
                bad.append(f"{rel}:{n}: {why}: {line.strip()[:100]}")
    return bad


PATH_RX = re.compile(
    r"(?<![\w./-])((?:src|docs|scripts|tests|benches|shaders|data|python|fuzz|examples|\.ci)"
    r"/[\w.{},/-]*[\w}]|\b[A-Z][A-Z_]+\.md\b)"
)


def expand_braces(text):
    m = re.search(r"\{([^{}]*)\}", text)
    if not m:
        return [text]
    out = []
    for alt in m.group(1).split(","):
        out += expand_braces(text[: m.start()] + alt + text[m.end() :])
    return out


def is_placeholder(path):
    """`passes/X/`, `splatter_NN.png`, a format string's `frame_{k:04}` or `frame_` prefix."""
    parts = path.split("/")
    return (
        any(re.fullmatch(r"(.*_)?[A-Z]{1,2}(\.\w+)?", p) for p in parts)
        or path.endswith("_")
        or "{" in path
        or "}" in path
    )


def stale_paths():
    """Repository paths named in tracked files that are not in the repository."""
    tracked = subprocess.run(
        ["git", "ls-files", "--cached", "--others", "--exclude-standard"],
        cwd=ROOT, capture_output=True, text=True, check=True,
    ).stdout.split()
    have = set(tracked)
    for t in tracked:
        have.update(str(a) for a in pathlib.PurePosixPath(t).parents)
    bad = []
    for rel, n, line in text_lines(tracked):
        for m in PATH_RX.finditer(line):
            for cand in expand_braces(m.group(1)):
                cand = cand.rstrip(".,/")
                if is_placeholder(cand) or cand in have:
                    continue
                bad.append(f"{rel}:{n}: names {cand}, which is not in the repository")
    return bad


def long_files():
    arch = (ROOT / "ARCHITECTURE.md").read_text()
    bad = []
    for p in sorted(SRC.rglob("*.rs")):
        n = len(p.read_text().splitlines())
        rel = p.relative_to(ROOT).as_posix()
        if n > LIMIT and f"`{rel}`" not in arch.split("## Long files")[-1]:
            bad.append(
                f"{rel}: {n} lines (over {LIMIT}; split it, or say why in ARCHITECTURE.md's \"Long files\" section)"
            )
    return bad


def main():
    ap = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    ap.add_argument(
        "--graph", action="store_true",
        help="print the module graph (each module and what it imports) instead of checking",
    )
    args = ap.parse_args()
    edges = graph()
    if args.graph:
        for m in sorted(edges):
            print(f"{name(m)} -> {', '.join(name(t) for t in sorted(edges[m])) or '-'}")
        return 0
    problems = []
    for comp in cycles(edges):
        detail = "; ".join(
            f"{name(a)} -> {name(b)}" for a in comp for b in sorted(edges[a]) if b in comp
        )
        problems.append(f"import cycle among {', '.join(name(m) for m in comp)} ({detail})")
    problems += forbidden_references()
    problems += long_files()
    problems += stale_paths()
    for p in problems:
        print(p)
    if problems:
        print(f"{len(problems)} structural problems")
        return 1
    print(f"structure: {len(edges)} modules, no import cycle, no outside references, no long files, no stale paths")
    return 0


if __name__ == "__main__":
    sys.exit(main())
