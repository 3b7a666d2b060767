"""Tests of scripts/layout-table, on small trees written to a temporary directory.

Standard library only (unittest), so CI runs it with the system's python3 before any venv:

    python3 -m unittest discover -s tests/python/layout -v
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import textwrap
import unittest
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "layout-table"

TREE = ["src/lib.rs", "src/main.rs", "src/run.rs", "src/flight/mod.rs", "src/flight/hub.rs", "docs/notes.md"]


def run(readme: str, files: list[str] = TREE) -> tuple[int, str]:
    """Writes `files` (empty) and README.md under a fresh directory, runs the script on them."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        for name in files:
            (root / name).parent.mkdir(parents=True, exist_ok=True)
            (root / name).write_text("", encoding="utf-8")
        (root / "README.md").write_text(textwrap.dedent(readme), encoding="utf-8")
        done = subprocess.run([sys.executable, str(SCRIPT), str(root / "README.md"), "src"], capture_output=True, text=True)
        return done.returncode, done.stdout + done.stderr


GOOD = """\
    # A project

    ## Layout

    | path | what |
    |---|---|
    | `src/lib.rs`, `src/main.rs` | the roots |
    | `src/run.rs` | `fly`: runs it (see `docs/notes.md`) |
    | `src/flight/` | the hub (`hub.rs`), its root `mod.rs` |

    ## Next
    | `src/gone.rs` | not the layout table |
    """


class LayoutTable(unittest.TestCase):
    def test_a_table_that_matches_the_tree_passes(self):
        rc, out = run(GOOD)
        self.assertEqual(rc, 0, out)

    def test_a_path_that_does_not_exist_fails_with_its_line(self):
        rc, out = run(GOOD.replace("`docs/notes.md`", "`docs/gone.md`"))
        self.assertEqual(rc, 1, out)
        self.assertIn("README.md:8: `docs/gone.md` does not exist", out)

    def test_a_file_name_not_in_the_rows_directory_fails(self):
        rc, out = run(GOOD.replace("`hub.rs`", "`tick.rs`"))
        self.assertEqual(rc, 1, out)
        self.assertIn("README.md:9: `tick.rs` is not in src/flight", out)

    def test_a_module_the_table_does_not_name_fails(self):
        rc, out = run(GOOD, TREE + ["src/view/mod.rs", "src/plot.rs"])
        self.assertEqual(rc, 1, out)
        self.assertIn("module `src/plot.rs` is not in the layout table", out)
        self.assertIn("module `src/view/` is not in the layout table", out)

    def test_a_readme_without_the_table_fails(self):
        rc, out = run("# A project\n\nNo layout here.\n")
        self.assertEqual(rc, 1, out)
        self.assertIn("no table under `## Layout`", out)


if __name__ == "__main__":
    unittest.main()
