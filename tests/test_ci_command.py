"""The README's test command and ``.ci/run``: the realtime tests run alone in a second session
that collects only the files named there (collecting every test file for two tests took 7-8 s
instead of 3.6-4.4), so those files must be exactly the ones that hold realtime tests, or a
realtime test would run in neither session."""
from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MARK = re.compile(r"^\s*@pytest\.mark\.realtime\b", re.M)


def realtime_files(command: str) -> set[str]:
    """The test files the ``-m realtime`` session of a command line collects."""
    part = command[command.rindex("-m realtime"):]
    return set(re.findall(r"tests/[\w/]+\.py", part))


def test_the_realtime_session_collects_exactly_the_files_with_realtime_tests():
    readme = [ln.strip() for ln in (ROOT / "README.md").read_text().splitlines()
              if "pytest" in ln and "-m realtime" in ln]
    ci = [ln.strip() for ln in (ROOT / ".ci" / "run").read_text().splitlines()
          if "pytest" in ln and "-m realtime" in ln and not ln.lstrip().startswith("#")]
    assert len(readme) == 1 and len(ci) == 1, (readme, ci)
    marked = {f"tests/{p.name}" for p in sorted((ROOT / "tests").glob("test_*.py"))
              if MARK.search(p.read_text())}
    assert marked                                              # the mark is still spelled so
    assert realtime_files(readme[0]) == marked, readme[0]
    assert realtime_files(ci[0]) == marked, ci[0]
