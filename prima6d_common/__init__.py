"""Plumbing shared by the project's packages, not part of any package's API: the strict
YAML config loader (``config``), the command-line runner (``cli``), progress display
(``progress``), memory-bounded child processes (``limits``) and temporary files of dead
runs (``tmpfiles``). It imports nothing heavier than the base install (numpy, rich,
typer, pydantic, PyYAML)."""
