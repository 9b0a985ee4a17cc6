"""Every ```bash block of README.md and docs/*.md runs, so that no command in the docs goes stale.

One test per file: its bash blocks, in order, form one script run by ``bash -euo pipefail``
in a fresh folder WORK that looks like the repository root (``WORK/configs`` links to
configs/, ``WORK/../shared`` to the repository's ../shared), with the venv's bin folder
first on PATH, headless EGL, 2 OpenMP threads and the session's built-in object cache.
A block right after a line ``<!-- not run: REASON -->`` is skipped (REASON must be given).
Blocks of other languages (``text``, ``python``, ``yaml``, ...) are never run.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
DOC_FILES = ["README.md", *sorted(f"docs/{p.name}" for p in (REPO / "docs").glob("*.md"))]
TIMEOUT_S = 900  # per file; the docs together are meant to take a few minutes on 2 cores
TAIL_LINES = 60

_FENCE = re.compile(r"^(?P<indent>\s*)(?P<fence>`{3,}|~{3,})(?P<info>.*)$")
_NOT_RUN = re.compile(r"^\s*<!--\s*not run\b:?(?P<reason>.*?)-->\s*$")


@dataclass(frozen=True)
class Block:
    """A fenced code block: 1-based number among the file's bash blocks, line of its
    opening fence, its code, and the reason it is not run (None = it runs)."""

    number: int
    line: int
    code: str
    skip_reason: str | None


def bash_blocks(text: str) -> list[Block]:
    """The fenced blocks whose info string is exactly ``bash``, in file order."""
    lines = text.splitlines()
    out: list[Block] = []
    i = 0
    while i < len(lines):
        m = _FENCE.match(lines[i])
        if not m or (m["fence"][0] == "`" and "`" in m["info"]):
            i += 1
            continue
        fence, indent, info = m["fence"], len(m["indent"]), m["info"].strip()
        start = i
        body: list[str] = []
        i += 1
        while i < len(lines):
            c = _FENCE.match(lines[i])
            if c and c["fence"][0] == fence[0] and len(c["fence"]) >= len(fence) and not c["info"].strip():
                break
            line = lines[i]
            body.append(line[indent:] if line[:indent].strip() == "" else line.lstrip())
            i += 1
        i += 1  # past the closing fence (or the end of the file)
        if info != "bash":
            continue
        prev = _NOT_RUN.match(lines[start - 1]) if start > 0 else None
        reason = prev["reason"].strip() if prev else None
        out.append(Block(len(out) + 1, start + 1, "\n".join(body), reason))
    return out


def test_block_parser():
    text = ("# t\n```bash\necho 1\n```\n\n<!-- not run: needs a GPU -->\n```bash\nnvidia-smi\n```\n"
            "```text\nnot bash\n```\n```bash title\nx\n```\n<!-- not run: -->\n```bash\ny\n```\n"
            "````bash\n```\ninner\n```\n````\n")
    blocks = bash_blocks(text)
    assert [(b.number, b.line, b.code, b.skip_reason) for b in blocks] == [
        (1, 2, "echo 1", None), (2, 7, "nvidia-smi", "needs a GPU"), (3, 17, "y", ""),
        (4, 20, "```\ninner\n```", None)]


def _script(rel: str, blocks: list[Block]) -> str:
    parts = []
    for b in blocks:
        if b.skip_reason is None:
            parts.append(f'echo "### block {b.number} of {rel} (line {b.line}) at ${{SECONDS}} s"\n{b.code}\n')
    return "\n".join(parts)


def _tail(text: str, n: int = TAIL_LINES) -> str:
    return "\n".join(text.splitlines()[-n:])


@pytest.mark.parametrize("rel", DOC_FILES)
def test_bash_blocks_run(rel: str, tmp_path: Path):
    blocks = bash_blocks((REPO / rel).read_text(encoding="utf-8"))
    for b in blocks:
        assert b.skip_reason is None or b.skip_reason, (
            f"{rel}:{b.line}: bash block {b.number} is marked not run without a reason "
            f"(write <!-- not run: REASON -->)")
    run = [b for b in blocks if b.skip_reason is None]
    if rel.startswith("docs/"):
        assert run, f"{rel}: no runnable ```bash block (every docs page shows at least one command that runs)"
    if not run:
        return
    work = tmp_path / "work"
    work.mkdir()
    (work / "configs").symlink_to(REPO / "configs", target_is_directory=True)
    (tmp_path / "shared").symlink_to(REPO.parent / "shared", target_is_directory=True)
    script = tmp_path / "doc.sh"
    script.write_text(_script(rel, blocks), encoding="utf-8")
    env = {**os.environ, "PATH": f"{BIN}{os.pathsep}{os.environ.get('PATH', '')}", "PYOPENGL_PLATFORM": "egl",
           "OMP_NUM_THREADS": "2", "COLUMNS": "120"}
    env.pop("VIRTUAL_ENV", None)
    log = tmp_path / "doc.log"
    start = time.perf_counter()
    # Output goes to a file, not a pipe: a block may start background processes (a Dask
    # scheduler) that inherit the descriptors. Own session, so that whatever is left of the
    # run's process group can be ended afterwards.
    with open(log, "wb") as f:
        proc = subprocess.Popen(["bash", "-euo", "pipefail", str(script)], cwd=work, env=env, stdout=f,
                                stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, start_new_session=True)
        try:
            rc = proc.wait(timeout=TIMEOUT_S)
        except subprocess.TimeoutExpired:
            rc = None
        finally:
            try:
                os.killpg(proc.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            proc.wait()
    elapsed = time.perf_counter() - start
    out = log.read_text(encoding="utf-8", errors="replace")
    markers = re.findall(rf"### block (\d+) of {re.escape(rel)} \(line", out)  # also after output without a newline
    where = f"block {markers[-1]}" if markers else "before the first block"
    failing = next((b for b in run if markers and b.number == int(markers[-1])), None)
    shown = f"\n--- {rel} {where} (line {failing.line}):\n{failing.code}\n" if failing else "\n"
    assert rc is not None, (f"{rel}: timed out after {TIMEOUT_S} s in {where}{shown}"
                            f"--- last {TAIL_LINES} lines of stdout/stderr:\n{_tail(out)}")
    assert rc == 0, (f"{rel}: exit code {rc} in {where} after {elapsed:.0f} s{shown}"
                     f"--- last {TAIL_LINES} lines of stdout/stderr:\n{_tail(out)}")
