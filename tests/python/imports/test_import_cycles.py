"""Tests of scripts/import-cycles, on small source trees written to a temporary directory.

Standard library only (unittest), so CI runs it with the system's python3 before any venv:

    python3 -m unittest discover -s tests/python/imports -v

Each tree is a dict of file contents; the script runs on it as a subprocess, the way CI calls it,
and its exit status and the cycles it prints are checked.
"""

from __future__ import annotations

import subprocess
import sys
import tempfile
import textwrap
import unittest
from pathlib import Path

SCRIPT = Path(__file__).resolve().parents[3] / "scripts" / "import-cycles"


def run(kind: str, files: dict[str, str]) -> tuple[int, str]:
    """Writes `files` under a fresh directory and runs the script on it: (exit status, stdout)."""
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp) / ("src" if kind == "rust" else "pkg")
        for name, text in files.items():
            path = root / name
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(textwrap.dedent(text), encoding="utf-8")
        done = subprocess.run([sys.executable, str(SCRIPT), kind, str(root)], capture_output=True, text=True)
        return done.returncode, done.stdout + done.stderr


LIB = "pub mod a;\npub mod b;\npub mod c;\npub use b::Thing;\n"


class RustCrates(unittest.TestCase):
    def test_a_crate_whose_modules_form_a_hierarchy_passes(self):
        rc, out = run("rust", {
            "lib.rs": LIB,
            "a.rs": "use crate::b::Thing;\nuse crate::c;\n",
            "b.rs": "use crate::c::f;\n",
            "c.rs": "pub fn f() {}\n",
        })
        self.assertEqual(rc, 0, out)
        self.assertIn("no import cycle", out)

    def test_two_modules_that_use_each_other_fail_with_the_lines_that_do_it(self):
        rc, out = run("rust", {
            "lib.rs": LIB,
            "a.rs": "use crate::b::Thing;\n",
            "b.rs": "pub struct Thing;\nfn g() { crate::a::f() }\n",
            "c.rs": "",
        })
        self.assertEqual(rc, 1, out)
        self.assertIn("a -> b -> a", out)
        self.assertIn("a.rs:1: use crate::b::Thing;", out)
        self.assertIn("b.rs:2: fn g() { crate::a::f() }", out)

    def test_a_longer_cycle_through_a_brace_group_and_a_root_reexport_is_found(self):
        rc, out = run("rust", {
            "lib.rs": LIB,
            "a.rs": "use crate::{b::Thing, c as see};\n",
            "b.rs": "use crate::c::{self, f};\n",
            "c.rs": "pub fn f(_: crate::Thing) {}\nuse super::a;\n",  # Thing is b's, re-exported
        })
        self.assertEqual(rc, 1, out)
        self.assertIn("a -> b -> c -> a", out)
        self.assertIn("b -> c -> b", out)

    def test_comments_doc_comments_and_strings_are_not_references(self):
        rc, out = run("rust", {
            "lib.rs": LIB,
            "a.rs": "use crate::b::Thing;\n",
            "b.rs": textwrap.dedent("""\
                //! Used by [`crate::a`]; see `crate::a::f`.
                /// Like [`crate::a::f`].
                pub struct Thing; // crate::a::f
                /* use crate::a; /* nested crate::a */ */
                const S: &str = "crate::a::f";
                const R: &str = r#"use crate::a;"#;
                const C: char = '"'; fn x<'a>(_: &'a str) {}
            """),
            "c.rs": "",
        })
        self.assertEqual(rc, 0, out)

    def test_a_module_and_its_submodules_may_refer_to_each_other(self):
        rc, out = run("rust", {
            "lib.rs": "pub mod a;\npub mod b;\n",
            "a/mod.rs": "pub mod x;\npub mod y;\nuse self::x::f;\nuse crate::b;\n",
            "a/x.rs": "use super::y::g;\nuse crate::a::y;\npub fn f() {}\n",
            "a/y.rs": "pub fn g() { super::x::f() }\n",
            "b.rs": "#[cfg(test)]\nmod tests {\n    use super::*;\n}\n",
        })
        self.assertEqual(rc, 0, out)

    def test_super_in_a_submodule_file_reaches_the_parent_not_the_root(self):
        # a/x.rs: `super::super::b` is crate::b; b uses a back.
        rc, out = run("rust", {
            "lib.rs": "pub mod a;\npub mod b;\n",
            "a/mod.rs": "pub mod x;\n",
            "a/x.rs": "fn f() { super::super::b::g() }\n",
            "b.rs": "pub fn g() {}\nuse crate::a::x;\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertIn("a -> b -> a", out)

    def test_super_inside_an_inline_test_module_is_the_file_itself(self):
        rc, out = run("rust", {
            "lib.rs": "pub mod a;\npub mod b;\n",
            "a.rs": "use crate::b::g;\n#[cfg(test)]\nmod tests {\n    use super::*;\n    use super::super::a;\n}\n",
            "b.rs": "pub fn g() {}\n",
        })
        self.assertEqual(rc, 0, out)


class PythonPackages(unittest.TestCase):
    def test_a_package_whose_modules_form_a_hierarchy_passes(self):
        rc, out = run("python", {
            "__init__.py": "from .a import run\n",
            "a.py": "from .b import f\nimport pkg.c\nimport os\n",
            "b.py": "from pkg.c import g\nfrom . import c\n",
            "c.py": "def g(): pass\n",
        })
        self.assertEqual(rc, 0, out)

    def test_an_import_inside_a_function_closes_a_cycle(self):
        rc, out = run("python", {
            "__init__.py": "",
            "a.py": "from .b import f\n",
            "b.py": "def f():\n    from .a import g\n    return g\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertIn("a -> b -> a", out)
        self.assertIn("b.py:2: from .a import g", out)

    def test_absolute_and_subpackage_imports_count(self):
        rc, out = run("python", {
            "__init__.py": "",
            "a.py": "import pkg.sub.x\n",
            "sub/__init__.py": "",
            "sub/x.py": "from ..a import y\n",
        })
        self.assertEqual(rc, 1, out)
        self.assertIn("a -> sub -> a", out)

    def test_strings_and_comments_are_not_imports(self):
        rc, out = run("python", {
            "__init__.py": "",
            "a.py": "from .b import f\n",
            "b.py": "# from .a import g\ndoc = 'from .a import g'\n",
        })
        self.assertEqual(rc, 0, out)


class Usage(unittest.TestCase):
    def test_a_missing_directory_or_kind_is_a_usage_error(self):
        done = subprocess.run([sys.executable, str(SCRIPT), "go", "."], capture_output=True, text=True)
        self.assertEqual(done.returncode, 2)
        done = subprocess.run([sys.executable, str(SCRIPT), "rust", "/nonexistent"], capture_output=True, text=True)
        self.assertEqual(done.returncode, 2)


if __name__ == "__main__":
    unittest.main()
