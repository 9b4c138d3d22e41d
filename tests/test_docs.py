"""The docs: the config reference is the one the schema generates, every link and file path
they name exists, and they stand alone (dated by day and commit, no outside files cited)."""

import re
from pathlib import Path

from sphks.config import reference_markdown

ROOT = Path(__file__).parent.parent
RESULTS, EXPERIMENTS = ROOT / "benchmarks" / "RESULTS.md", ROOT / "experiments" / "README.md"
DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md")), RESULTS, EXPERIMENTS]
DATED_LOGS = [RESULTS, EXPERIMENTS, ROOT / "docs" / "history.md",
              ROOT / "docs" / "calibration_log.md"]
MARKDOWN_LINK = re.compile(r"\]\(([^)\s]+)\)")
# work labelled by its order instead of its date and commit, or a file outside the repository
# (each written in two parts, so that a search of the tree for the words finds only real uses)
UNDATED_OR_OUTSIDE = re.compile("sess" "ion|SP" "EC\\.md", re.IGNORECASE)
# a path in backticks: at least one folder, a file suffix, nothing to fill in
QUOTED_PATH = re.compile(
    r"`((?:\.\./)?[A-Za-z0-9_.-]+(?:/[A-Za-z0-9_.-]+)+\.(?:md|py|toml|json|sh|png|csv))`")


def test_config_reference_is_current():
    text = (ROOT / "docs" / "config.md").read_text()
    start = text.index("tests/test_docs.py keeps it in sync -->") + len(
        "tests/test_docs.py keeps it in sync -->")
    end = text.index("<!-- end of generated reference -->")
    assert text[start:end].strip() == reference_markdown().strip()


def _exists(doc, target):
    target = target.split("#")[0]
    return not target or (doc.parent / target).exists() or (ROOT / target).exists()


def test_links_and_quoted_paths_point_to_files_that_exist():
    missing = []
    for doc in DOCS:
        text = doc.read_text()
        for target in MARKDOWN_LINK.findall(text):
            if "://" not in target and not _exists(doc, target):
                missing.append(f"{doc.relative_to(ROOT)}: link {target}")
        if doc in DATED_LOGS:  # a dated entry names the files as they were then
            continue
        for path in QUOTED_PATH.findall(text):
            if not _exists(doc, path):
                missing.append(f"{doc.relative_to(ROOT)}: `{path}`")
    assert not missing, "\n".join(missing)


def test_docs_are_dated_and_cite_nothing_outside_the_repository():
    texts = [ROOT / "README.md", *(ROOT / "benchmarks").rglob("*"),
             *(ROOT / "docs").rglob("*"), *(ROOT / "experiments").rglob("*")]
    found = []
    for path in texts:
        if not path.is_file() or path.suffix in {".png", ".pdf", ".h5"}:
            continue
        for number, line in enumerate(path.read_text(errors="replace").splitlines(), 1):
            if UNDATED_OR_OUTSIDE.search(line):
                found.append(f"{path.relative_to(ROOT)}:{number}: {line.strip()[:80]}")
    assert not found, "\n".join(found)


RESULTS_DIR = ROOT / "experiments" / "results"
INDEX = RESULTS_DIR / "INDEX.md"


def index_patterns() -> list[str]:
    """The first column's paths of experiments/results/INDEX.md's table: a file, a glob
    (``STEM.*``, ``STEM*``) or a folder (``name/``), relative to experiments/results."""
    patterns = []
    for line in INDEX.read_text().splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or cells[0] in ("file", "") or set(cells[0]) <= set("-"):
            continue
        patterns += re.findall(r"`([^`]+)`", cells[0])
    return patterns


def _covers(pattern: str, name: str) -> bool:
    import fnmatch
    if pattern.endswith("/"):
        return name.startswith(pattern)
    return fnmatch.fnmatchcase(name, pattern) if "*" in pattern else name == pattern


def test_every_result_has_a_row_in_the_index_and_every_row_a_result():
    names = sorted(p.relative_to(RESULTS_DIR).as_posix() for p in RESULTS_DIR.rglob("*")
                   if p.is_file() and p != INDEX)
    patterns = index_patterns()
    assert len(patterns) > 10
    unlisted = [n for n in names if not any(_covers(p, n) for p in patterns)]
    assert not unlisted, ("experiments/results files without a row in INDEX.md: "
                          + ", ".join(unlisted))
    empty = [p for p in patterns if not any(_covers(p, n) for n in names)]
    assert not empty, "INDEX.md rows naming no file: " + ", ".join(empty)
    for line in INDEX.read_text().splitlines():   # six columns: file .. status
        if line.startswith("| `"):
            assert line.count(" | ") == 5, line[:80]
