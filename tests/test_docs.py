"""The documentation resolves: every equation label the code cites has its entry in docs/method.md, and
every repository path that README.md, docs/ and the code cite exists."""

import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
CODE_DIRS = ("src", "tests", "benchmarks", "scripts", "examples")
TEXT_SUFFIXES = (".py", ".md", ".sh")

LABEL = r"[a-z][a-z0-9_]*"
SNAKE_LABEL = r"[a-z][a-z0-9]*_[a-z0-9_]*"
# Citations look like "eq. <x>", "eqs. <x>-<y>", "eq. <x>, <y>", "eq. <x> / <y>" or "alg. <x>". Labels after
# the first must contain an underscore,
# so that "eq. imle_nearest, mean over the chunk" cites one label, not two.
CITATION = re.compile(rf"\b(eqs?|alg)\.\s+({LABEL}(?:\s*[,/\-–]\s*{SNAKE_LABEL})*)", re.IGNORECASE)
HEADING = re.compile(rf"^#+\s+(eq|alg)\.\s+({LABEL})\b", re.MULTILINE)
# A path from the repository root, not inside a longer path or a URL; templates such as
# benchmarks/results/<task>_<policy>_<steps>steps.json are skipped.
REPO_PATH = re.compile(r"(?<![\w./-])((?:src|tests|benchmarks|docs|scripts|examples|shared)/[\w./<>*{},-]*)")
TEMPLATE = re.compile(r"[<>*{}]")
MARKDOWN_FILE = re.compile(r"(?<![\w./-])([\w-]+\.md)\b")
LINK = re.compile(r"\]\(([^)\s#]+)(?:#[^)\s]*)?\)")


def text_files() -> list[Path]:
    files = [p for d in CODE_DIRS for p in (ROOT / d).rglob("*") if p.suffix in TEXT_SUFFIXES]
    return files + [ROOT / "README.md", *(ROOT / "docs").glob("*.md")]


def cited_labels(text: str) -> set[tuple[str, str]]:
    cited = set()
    for kind, labels in CITATION.findall(text):
        kind = "alg" if kind.lower() == "alg" else "eq"
        cited |= {(kind, label.lower()) for label in re.split(r"\s*[,/\-–]\s*", labels)}
    return cited


def documented_labels() -> list[tuple[str, str]]:
    return [(kind.lower(), label) for kind, label in HEADING.findall((ROOT / "docs" / "method.md").read_text())]


def test_citation_parser():
    text = "(eq. ssm_recurrence_revised, shape (b, h)) eqs. point_local_feat-pc_global_feat; Eq. total_loss; " \
           "eq. image_token / pc_token; eq. symplectic_euler / alg. inference"
    assert cited_labels(text) == {
        ("eq", "ssm_recurrence_revised"), ("eq", "point_local_feat"), ("eq", "pc_global_feat"),
        ("eq", "total_loss"), ("eq", "image_token"), ("eq", "pc_token"), ("eq", "symplectic_euler"),
        ("alg", "inference"),
    }


def test_every_cited_equation_is_in_method_md():
    cited = {}
    for path in text_files():
        for key in cited_labels(path.read_text()):
            cited.setdefault(key, path.relative_to(ROOT))
    assert len(cited) > 30, "the citation scan found almost nothing; is the pattern broken?"
    documented = set(documented_labels())
    missing = {f"{kind}. {label}": str(path) for (kind, label), path in cited.items() if (kind, label) not in documented}
    assert not missing, f"cited but without a heading in docs/method.md: {missing}"


def test_method_md_headings_are_unique():
    labels = documented_labels()
    assert len(labels) == len(set(labels))


def cited_paths(path: Path) -> list[tuple[str, Path]]:
    """(as written, where it must exist) for every repository path and markdown link in one file."""
    text = path.read_text()
    paths = [p.rstrip(".,-") for p in REPO_PATH.findall(text)]
    found = [(p, ROOT / p) for p in paths if not TEMPLATE.search(p)]
    found += [(name, ROOT / name) for name in MARKDOWN_FILE.findall(text)]
    if path.suffix == ".md":
        found += [(link, path.parent / link) for link in LINK.findall(text) if not re.match(r"[a-z]+:", link)]
    return found


@pytest.mark.parametrize("path", text_files(), ids=lambda p: str(p.relative_to(ROOT)))
def test_cited_paths_exist(path: Path):
    names = {p.name for p in text_files()} | {p.name for p in ROOT.iterdir()}
    missing = []
    for written, target in cited_paths(path):
        bare_name = "/" not in written
        if not (target.exists() or (bare_name and written in names)):
            missing.append(written)
    assert not missing, f"{path.relative_to(ROOT)} cites paths that are not in the repository: {missing}"
