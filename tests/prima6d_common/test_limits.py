"""Budgets: estimates refused before the work, and memory-limited child processes whose
failures become one line."""

from __future__ import annotations

import os

import pytest

from prima6d_common.limits import BudgetError, check_budget, mem_limit_mb, run_limited


def test_a_result_comes_back():
    assert run_limited(sum, [1, 2, 3], what="sum", limit_mb=1024) == 6
    assert run_limited(divmod, 17, 5, what="divmod", limit_mb=1024) == (3, 2)


def test_running_out_of_memory_is_one_line():
    with pytest.raises(BudgetError) as e:
        run_limited(bytearray, 2 * 2**30, what="a 2 GB buffer", limit_mb=512)  # 2 GB under 512 MB
    assert str(e.value) == ("a 2 GB buffer: ran out of its 512 MB memory limit "
                            "(set PRIMA6D_MEM_LIMIT_MB to allow more)")


def test_a_child_killed_by_a_signal_is_one_line():
    with pytest.raises(BudgetError) as e:
        run_limited(os.abort, what="a crash", limit_mb=1024)
    assert str(e.value).startswith("a crash: the child process died (killed by SIGABRT)")
    assert "\n" not in str(e.value)


def test_another_error_in_the_child_keeps_its_message():
    with pytest.raises(BudgetError, match=r"^parse: ValueError: invalid literal for int\(\) with base 10: 'x'$"):
        run_limited(int, "x", what="parse", limit_mb=1024)


def test_estimates_over_the_limit_are_refused(monkeypatch):
    check_budget("a step", 99.0, "a grid", limit_mb=100)
    with pytest.raises(BudgetError, match=r"^a step: needs about 101 MB \(a grid\), over the 100 MB limit"):
        check_budget("a step", 101.0, "a grid", limit_mb=100)
    monkeypatch.setenv("PRIMA6D_MEM_LIMIT_MB", "2000")
    assert mem_limit_mb() == 2000
    monkeypatch.setenv("PRIMA6D_MEM_LIMIT_MB", "lots")
    with pytest.raises(BudgetError, match="PRIMA6D_MEM_LIMIT_MB='lots': not an integer"):
        mem_limit_mb()
