"""Module size (issue 24, item 7): no module of the five packages grows past 500 lines, so that each
stays one job whose name says what it holds (docs/architecture.md, "Hygiene")."""
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
PACKAGES = ("fluid_mps", "structure_fem", "adapters", "coupler", "mpsfem")
MAX_LINES = 500

#: modules still above the limit, each with the change that brings it under; remove an entry once
#: its module is under (the test fails on an entry that is no longer needed)
ALLOWED: set = set()  # empty: coupling.py came under with the scheme classes, coupled.py with recorder.py


def _line_counts() -> dict[str, int]:
    return {p.relative_to(ROOT).as_posix(): len(p.read_text().splitlines())
            for pkg in PACKAGES for p in sorted((ROOT / pkg).rglob("*.py"))}


def test_no_module_of_the_packages_is_longer_than_500_lines():
    too_long = {m: n for m, n in _line_counts().items() if n > MAX_LINES and m not in ALLOWED}
    assert too_long == {}, f"modules over {MAX_LINES} lines (split them by job): {too_long}"


def test_the_allow_list_names_only_modules_still_over_the_limit():
    counts = _line_counts()
    stale = sorted(m for m in ALLOWED if counts.get(m, 0) <= MAX_LINES)
    assert stale == [], f"remove from ALLOWED (gone or now under {MAX_LINES} lines): {stale}"
