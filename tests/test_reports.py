"""reports/ holds curated results only: every tracked file there is cited by the README or a docs/
page (by its path or its folder's) or listed in reports/README.md with the command that regenerates
it, and every reports/ path the README and docs cite exists (tracked, or an ignored location a command
writes, such as reports/figures/).

Plain reads and ``git ls-files`` / ``git check-ignore``; no project imports."""
from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
INDEX = ROOT / "reports" / "README.md"
# A citation of reports/ or reports/benchmarks/ as a whole covers nothing: they hold everything.
TOO_WIDE = {"reports", "reports/benchmarks"}
# reports/<path> in prose, inline code or a relative link (../reports/...); stops at a placeholder
# (<experiment>), a space, a quote, a bracket or a comma.
CITED = re.compile(r"(?<![\w-])reports/[\w./-]*")


def git(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(["git", *args], cwd=ROOT, capture_output=True, text=True)


@pytest.fixture(scope="module")
def tracked() -> list[str]:
    if shutil.which("git") is None or git("rev-parse", "--git-dir").returncode != 0:
        pytest.skip("not a git checkout")
    files = git("ls-files", "reports").stdout.splitlines()
    assert files, "git ls-files reports lists nothing"
    return files


def pages() -> list[Path]:
    return [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]


def citations() -> dict[str, list[str]]:
    """Each reports/ path the README and docs cite (no trailing slash or dot) -> where."""
    out: dict[str, list[str]] = {}
    for page in pages():
        for number, line in enumerate(page.read_text(encoding="utf-8").splitlines(), 1):
            for match in CITED.finditer(line):
                path = match.group(0).rstrip("./")
                out.setdefault(path, []).append(f"{page.relative_to(ROOT)}:{number}")
    return out


def index_rows() -> list[tuple[list[str], str]]:
    """reports/README.md's table: (the paths of the first cell, repo-relative; the command cell).

    The first cell names files or folders relative to reports/ in backticks; an entry without a
    slash sits in the folder of the entry before it (`ui/runs.png`, `run_video.png`)."""
    rows = []
    for line in INDEX.read_text(encoding="utf-8").splitlines():
        cells = [c.strip() for c in line.strip().strip("|").split("|")]
        if not line.startswith("|") or len(cells) < 4 or set(cells[0]) <= set("-: ") or cells[0] == "file or folder":
            continue
        paths, folder = [], ""
        for name in re.findall(r"`([^`]+)`", cells[0]):
            if "/" in name.rstrip("/"):
                folder = name.rstrip("/").rsplit("/", 1)[0]
                paths.append(f"reports/{name}".rstrip("/"))
            elif name.endswith("/"):  # a top-level folder: dataset/
                folder = name.rstrip("/")
                paths.append(f"reports/{folder}")
            else:
                paths.append(f"reports/{folder}/{name}" if folder else f"reports/{name}")
        rows.append((paths, cells[2]))
    return rows


def covers(path: str, file: str) -> bool:
    return file == path or file.startswith(path + "/")


def test_the_citation_pattern_reads_paths_and_links():
    line = "in `reports/ui/` (see ![x](../reports/ui/runs.png)); reports/figures/<experiment>/ and reports/a.md."
    assert [m.group(0).rstrip("./") for m in CITED.finditer(line)] == [
        "reports/ui", "reports/ui/runs.png", "reports/figures", "reports/a.md"]
    assert not CITED.search("platform/report/build.py, myreports/x")


def test_the_index_has_rows_and_a_command_in_each(tracked):
    rows = index_rows()
    assert len(rows) >= 5, "reports/README.md's table is missing or unreadable"
    for paths, command in rows:
        assert paths, f"an index row names no file: {command}"
        assert command, f"no command for {paths}"


def test_every_index_entry_exists(tracked):
    stale = [path for paths, _ in index_rows() for path in paths if not any(covers(path, f) for f in tracked)]
    assert not stale, f"reports/README.md lists what is not tracked: {stale}"


def test_every_tracked_report_is_cited_or_indexed(tracked):
    cited = [path for path in citations() if path not in TOO_WIDE]
    indexed = [path for paths, _ in index_rows() for path in paths if path not in TOO_WIDE]
    orphans = [f for f in tracked if f != "reports/README.md"
               and not any(covers(p, f) for p in cited) and not any(covers(p, f) for p in indexed)]
    assert not orphans, (f"{len(orphans)} tracked files under reports/ are cited nowhere and not in "
                         f"reports/README.md's index (git rm a regenerated output, or index it): {orphans}")


def test_every_cited_reports_path_exists_or_is_an_ignored_output(tracked):
    missing = []
    for path, where in citations().items():
        if any(covers(path, f) for f in tracked):
            continue
        # written by a command, not kept (a folder pattern such as reports/figures/ needs its slash)
        if any(git("check-ignore", "-q", "--no-index", p).returncode == 0 for p in (path, path + "/")):
            continue
        missing.append(f"{path} ({', '.join(where)})")
    assert not missing, f"cited but neither tracked nor an ignored output location: {missing}"
