"""Plain progress lines when stdout is not a terminal: every 10 %, every 30 s, and at the end."""

from __future__ import annotations

import io

from prima6d_common.progress import LogProgress, progress


class Clock:
    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t


def test_lines_at_each_tenth_and_at_the_end():
    out, clock = io.StringIO(), Clock()
    with LogProgress("images", stream=out, clock=clock) as p:
        task = p.add_task("", total=200)
        for _ in range(200):
            clock.t += 0.5
            p.update(task, advance=1)
    lines = out.getvalue().splitlines()
    assert len(lines) == 10  # 20, 40, ..., 200 of 200
    assert lines[0].startswith("images 20/200 (10%) 2/s elapsed 0:00:10 eta 0:01:30")
    assert lines[-1].startswith("images 200/200 (100%) 2/s elapsed 0:01:40") and "eta" not in lines[-1]


def test_a_slow_task_prints_every_30_s_and_unknown_totals_too():
    out, clock = io.StringIO(), Clock()
    p = LogProgress("scenes", stream=out, clock=clock)
    a = p.add_task("", total=1000)
    b = p.add_task("", name="obj 5")  # total unknown
    for k in range(1, 91):  # 90 s, 1 item per second: 9 % of a, never a tenth
        clock.t = float(k)
        p.update(a, completed=k)
        p.update(b, completed=2 * k, description="loss 0.5")
    lines = out.getvalue().splitlines()
    a_lines = [ln for ln in lines if ln.startswith("scenes")]
    b_lines = [ln for ln in lines if ln.startswith("obj 5")]
    assert [ln.split()[1] for ln in a_lines] == ["30/1000", "60/1000", "90/1000"]
    assert [ln.split()[2] for ln in b_lines] == ["60", "120", "180"] and b_lines[0].endswith("| loss 0.5")


def test_the_end_is_printed_when_a_total_is_never_reached():
    out, clock = io.StringIO(), Clock()
    with LogProgress("frames", stream=out, clock=clock) as p:
        t = p.add_task("")
        clock.t = 3.0
        p.update(t, completed=7)
    assert out.getvalue() == "frames 7 2.33/s elapsed 0:00:03\n"


def test_progress_is_plain_lines_when_stdout_is_not_a_terminal():
    p = progress(name="x")
    assert isinstance(p, LogProgress)  # pytest captures stdout: not a terminal
    assert not isinstance(progress(name="x", disable=True), LogProgress)
