"""The README and docs stay true: links resolve, named commands exist, the example runs."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

from cass.cli import main

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = [README, *sorted((ROOT / "docs").glob("*.md"))]
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"```(\w*)\n(.*?)```", re.S)
INLINE = re.compile(r"`([^`\n]+)`")


def _slug(heading: str) -> str:
    """GitHub's anchor of a Markdown heading."""
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower())
    return text.replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text())
    return {_slug(m) for m in re.findall(r"^#+ (.+)$", text, re.M)}


def _code_spans(text: str) -> list[str]:
    """Every line of the fenced blocks, and every inline code span."""
    spans = [line for _, body in FENCE.findall(text) for line in body.splitlines()]
    return spans + INLINE.findall(FENCE.sub("", text))


def test_readme_is_short():
    assert len(README.read_text()) <= 15_000


@pytest.mark.parametrize("doc", DOCS, ids=lambda p: p.name)
def test_relative_links_resolve(doc):
    for target in LINK.findall(FENCE.sub("", doc.read_text())):
        if re.match(r"[a-z]+://", target):
            continue
        path, _, anchor = target.partition("#")
        dest = (doc.parent / path).resolve() if path else doc
        assert dest.exists(), f"{doc.name}: link {target!r} points to nothing"
        if anchor and dest.suffix == ".md":
            assert anchor in _anchors(dest), f"{doc.name}: no heading for {target!r}"


def _named_commands() -> set[str]:
    names = set()
    for doc in DOCS:
        for span in _code_spans(doc.read_text()):
            names.update(re.findall(r"(?:^|[\s(])cass ([a-z][a-z-]*)", span.strip()))
    return names


def test_docs_name_commands():
    # a sanity check of the parsing itself, so the next test cannot pass on nothing
    assert {"predict", "infer", "train", "generate", "evaluate", "demo"} <= _named_commands()


@pytest.mark.parametrize("command", sorted(_named_commands()))
def test_every_named_command_exists(command, capsys):
    with pytest.raises(SystemExit) as exit_:
        main([command, "--help"])
    assert exit_.value.code == 0, f"`cass {command} --help` failed"


def test_readme_python_example_runs_as_a_script(tmp_path):
    blocks = [body for lang, body in FENCE.findall(README.read_text()) if lang == "python"]
    assert len(blocks) == 1
    script = tmp_path / "example.py"
    script.write_text(blocks[0])
    run = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, capture_output=True, text=True, timeout=600
    )
    assert run.returncode == 0, run.stderr[-3000:]
    assert "# NOCS evaluation" in run.stdout
    assert (tmp_path / "data" / "example" / "test").is_dir()
