"""The documentation holds together, and nothing in the repository cites files outside it.

- Every relative Markdown link (`[text](target)`, `[text](target#anchor)`) in README.md,
  docs/ and the other Markdown files resolves to a file or folder of the repository, and
  an anchor to a heading of the target (GitHub's heading ids).
- Every `docs/<name>.md` that a Markdown file names outside its code blocks exists.
- No file names a path outside the repository (a shared notes folder beside the clone)
  or a tracker issue by its number: a reader of the repository has neither.
- Every abbreviated commit that a page or a module cites (where a figure came from) is
  in the history: a reader can check it out.
"""

from __future__ import annotations

import re
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SKIP_DIRS = {".git", ".venv", ".dvc", "data", "models", "reports", "logs", "mlartifacts"}

LINK = re.compile(r"(?<!!)\[[^\]]*\]\(\s*<?([^)\s>]+)>?(?:\s+\"[^\"]*\")?\s*\)")
IMAGE = re.compile(r"!\[[^\]]*\]\(\s*([^)\s]+)\s*\)")
FENCE = re.compile(r"^[ \t]*(```|~~~).*?^[ \t]*\1", re.MULTILINE | re.DOTALL)
HEADING = re.compile(r"^#{1,6}\s+(.+?)\s*#*\s*$", re.MULTILINE)
DOC_NAME = re.compile(r"(?<![\w/.])docs/[\w.-]+\.md\b")
# Written so that this file does not match itself.
OUTSIDE = re.compile(r"\.\./" + "shared|" + "shared" + r"/notes|\bissue\s+#?\d+", re.IGNORECASE)


def repository_files() -> list[Path]:
    """Tracked files and untracked ones git does not ignore; a walk without git."""
    try:
        listed = subprocess.run(
            ["git", "ls-files", "--cached", "--others", "--exclude-standard", "-z"],
            cwd=ROOT,
            capture_output=True,
            check=True,
        ).stdout.decode()
        files = [ROOT / name for name in listed.split("\0") if name]
    except (OSError, subprocess.CalledProcessError):
        files = [
            p
            for p in ROOT.rglob("*")
            if p.is_file() and not SKIP_DIRS.intersection(p.relative_to(ROOT).parts[:1])
        ]
    return sorted(p for p in files if p.is_file())


def markdown_files() -> list[Path]:
    return [p for p in repository_files() if p.suffix == ".md"]


def slug(heading: str) -> str:
    """GitHub's id of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = re.sub(r"\[([^\]]*)\]\([^)]*\)", r"\1", heading)  # a link keeps its text
    return re.sub(r"[^\w\- ]", "", text.strip().lower()).replace(" ", "-")


def anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    found: set[str] = set()
    for heading in HEADING.findall(text):
        base = slug(heading)
        name, n = base, 0
        while name in found:  # repeated headings get -1, -2, ...
            n += 1
            name = f"{base}-{n}"
        found.add(name)
    return found


def links(path: Path) -> list[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    return LINK.findall(text) + IMAGE.findall(text)


def test_markdown_files_are_found() -> None:
    names = {p.relative_to(ROOT).as_posix() for p in markdown_files()}
    assert {"README.md", "docs/architecture.md", "docs/usage.md"} <= names


@pytest.mark.parametrize("doc", markdown_files(), ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(doc: Path) -> None:
    broken = []
    for target in links(doc):
        if re.match(r"[a-z][a-z0-9+.-]*:", target, re.IGNORECASE):  # http:, mailto:, ...
            continue
        path, _, anchor = target.partition("#")
        resolved = (doc.parent / path).resolve() if path else doc
        if not resolved.exists():
            broken.append(f"{target}: no such file")
        elif not resolved.is_relative_to(ROOT):
            broken.append(f"{target}: outside the repository")
        elif anchor and resolved.suffix == ".md" and anchor not in anchors(resolved):
            broken.append(f"{target}: no heading #{anchor} in {resolved.name}")
    assert not broken, f"{doc.relative_to(ROOT)}: " + "; ".join(broken)


def test_every_docs_page_named_exists() -> None:
    missing = []
    for path in markdown_files():
        text = FENCE.sub("", path.read_text(encoding="utf-8"))  # commands may write pages
        missing += [
            f"{path.relative_to(ROOT)}: {name}"
            for name in DOC_NAME.findall(text)
            if not (ROOT / name).is_file()
        ]
    assert not missing


def test_nothing_cites_files_or_issues_outside_the_repository() -> None:
    found = []
    for path in repository_files():
        try:
            text = path.read_text(encoding="utf-8")
        except UnicodeDecodeError:  # binary
            continue
        for number, line in enumerate(text.splitlines(), 1):
            if OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()}")
    assert not found, "\n".join(found)


def test_the_outside_pattern_catches_what_it_should() -> None:
    for bad in ("see ../" + "shared/x", "shared" + "/notes/a.md", "Issue " + "12", "issue #" + "3"):
        assert OUTSIDE.search(bad), bad
    for fine in ("dvc remote add -d -f shared /x", "treeverse/dvc#10750", "issues"):
        assert not OUTSIDE.search(fine), fine


# An abbreviated commit as the pages write them: seven hex digits, a digit and a letter.
COMMIT = re.compile(r"(?<![\w/#.-])(?=[0-9a-f]*[0-9])(?=[0-9a-f]*[a-f])[0-9a-f]{7}(?![\w/-])")


def cited_commits(text: str) -> set[str]:
    return set(COMMIT.findall(FENCE.sub("", text)))


def test_the_commit_pattern_catches_what_it_should() -> None:
    text = "at 74644ea (the code of 5d90aa6), sha256 0123abcd0123abcd, #1f77b4, dead"
    assert cited_commits(text + "\n```\n9999aaa\n```\n") == {"74644ea", "5d90aa6"}


def test_every_commit_a_page_cites_is_in_the_history() -> None:
    """A figure is said to come from a commit: that commit must be one a reader can check
    out (work recommitted under a new hash once left pages naming commits that never
    landed). Skips outside a full git clone."""
    shallow = subprocess.run(
        ["git", "rev-parse", "--is-shallow-repository"], cwd=ROOT, capture_output=True, text=True
    )
    if shallow.returncode != 0 or shallow.stdout.strip() != "false":
        pytest.skip("not a full git clone: the history to check against is missing")
    sources = [p for p in repository_files() if p.suffix == ".md"]
    sources += [p for p in repository_files() if p.suffix == ".py" and p.parts[-2] != "tests"]
    cited = {c: p for p in sources for c in cited_commits(p.read_text(encoding="utf-8"))}
    lines = "".join(f"{c}^{{commit}}\n" for c in sorted(cited))
    checked = subprocess.run(
        ["git", "cat-file", "--batch-check"], cwd=ROOT, input=lines, capture_output=True,
        text=True, check=True,
    ).stdout  # fmt: skip
    missing = [line.split()[0].removesuffix("^{commit}") for line in checked.splitlines()
               if line.endswith(" missing")]  # fmt: skip
    assert not missing, {c: str(cited[c].relative_to(ROOT)) for c in missing}
