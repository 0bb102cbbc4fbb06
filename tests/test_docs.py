"""The documentation runs as written: every bash or Python block in README.md and docs/ is marked, and the
blocks marked to run do.

A block is marked by an HTML comment on the line before its fence:

    <!-- doc-test: run -->                          run it in the default suite
    <!-- doc-test: run slow; expect: ^True -->      run it in the slow suite; its output must match the regex
    <!-- doc-test: skip: REASON -->                 not run, and REASON says why

Each document's blocks run in order in one fresh directory (a reader follows a page from the top), with the
repository's examples/ and benchmarks/ beside them and this interpreter's ``simpact`` on the PATH.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
RUNNABLE = {"bash", "sh", "python"}
MARK = re.compile(r"^<!-- doc-test: (run( slow)?(; expect: (?P<expect>.+?))?|skip: (?P<why>.+?)) -->$")


@dataclass(frozen=True)
class Block:
    doc: Path
    line: int  # of the opening fence, 1-based
    lang: str
    code: str
    mark: str | None  # the marker line, or None
    run: bool
    slow: bool
    expect: str | None
    why: str | None


def blocks(doc: Path) -> list[Block]:
    """The fenced bash/sh/python blocks of ``doc``, with their markers."""
    lines = doc.read_text(encoding="utf-8").splitlines()
    out, i = [], 0
    while i < len(lines):
        if lines[i].startswith("```"):
            lang, start = lines[i][3:].strip(), i
            j = i + 1
            while j < len(lines) and not lines[j].startswith("```"):
                j += 1
            if lang in RUNNABLE:
                prev = lines[start - 1] if start > 0 else ""
                m = MARK.match(prev)
                out.append(
                    Block(
                        doc,
                        start + 1,
                        lang,
                        "\n".join(lines[start + 1 : j]) + "\n",
                        prev if m else None,
                        bool(m and m.group(1).startswith("run")),
                        bool(m and m.group(2)),
                        m.group("expect") if m else None,
                        m.group("why") if m else None,
                    )
                )
            i = j + 1
        else:
            i += 1
    return out


def _id(b: Block) -> str:
    return f"{b.doc.relative_to(ROOT)}:{b.line}"


def test_every_runnable_block_says_whether_it_runs_and_a_skipped_one_why():
    """No bash or Python block in README.md or docs/ is left unmarked, and no skip lacks its reason."""
    unmarked = [_id(b) for d in DOCS for b in blocks(d) if b.mark is None or (not b.run and not b.why)]
    assert not unmarked, "mark these blocks (tests/test_docs.py says how): " + ", ".join(unmarked)


def test_the_marker_parser_reads_run_slow_expect_and_skip(tmp_path):
    """The markers mean what the module docstring says."""
    doc = tmp_path / "d.md"
    doc.write_text(
        "<!-- doc-test: run slow; expect: ^ok -->\n```bash\necho ok\n```\n\n"
        "<!-- doc-test: skip: needs a robot -->\n```python\nmove()\n```\n\n```json\n{}\n```\n```python\nx\n```\n"
    )
    a, b, c = blocks(doc)
    assert (a.run, a.slow, a.expect, a.code) == (True, True, "^ok", "echo ok\n")
    assert (b.run, b.why) == (False, "needs a robot") and c.mark is None


def _run_doc(doc: Path, slow: bool, tmp_path: Path) -> None:
    todo = [b for b in blocks(doc) if b.run and b.slow == slow]
    if not todo:
        pytest.skip("nothing to run at this speed")
    for name in ("examples", "benchmarks"):
        (tmp_path / name).symlink_to(ROOT / name)
    env = {
        **os.environ,
        "PATH": f"{Path(sys.executable).parent}{os.pathsep}{os.environ.get('PATH', '')}",
        "MPLBACKEND": "Agg",
    }
    # A page's fast blocks run before its slow ones: a slow block may use what a fast one wrote.
    prior = [b for b in blocks(doc) if b.run and not b.slow] if slow else []
    for b in prior + todo:
        cmd = ["bash", "-euo", "pipefail", "-c", b.code] if b.lang != "python" else [sys.executable, "-c", b.code]
        r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
        assert r.returncode == 0, f"{_id(b)} exited {r.returncode}:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
        if b.expect and b in todo:
            assert re.search(b.expect, r.stdout, re.M), f"{_id(b)} printed {r.stdout[-2000:]!r}, not /{b.expect}/"


@pytest.mark.parametrize(
    "doc", [d for d in DOCS if any(b.run and not b.slow for b in blocks(d))], ids=lambda d: str(d.relative_to(ROOT))
)
def test_the_documented_blocks_run_as_written(doc, tmp_path):
    """Each page's blocks marked `run` exit 0 in order, and print what their `expect` says."""
    _run_doc(doc, False, tmp_path)


@pytest.mark.slow
@pytest.mark.parametrize(
    "doc", [d for d in DOCS if any(b.run and b.slow for b in blocks(d))], ids=lambda d: str(d.relative_to(ROOT))
)
def test_the_documented_slow_blocks_run_as_written(doc, tmp_path):
    """Each page's blocks marked `run slow` exit 0, after the page's fast blocks, and print what they expect."""
    _run_doc(doc, True, tmp_path)
