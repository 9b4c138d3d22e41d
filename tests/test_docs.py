"""The README's config reference is the one the schema generates."""

from pathlib import Path

from sphks.config import reference_markdown


def test_readme_config_reference_is_current():
    readme = (Path(__file__).parent.parent / "README.md").read_text()
    start = readme.index("tests/test_docs.py keeps it in sync -->") + len(
        "tests/test_docs.py keeps it in sync -->")
    end = readme.index("<!-- end of generated reference -->")
    assert readme[start:end].strip() == reference_markdown().strip()
