"""The figures a person looks at first, rendered to PNG as a viewer would show them.

`swarmctl sim` writes trajectory.svg into its run directory; `swarmctl eval --plots` writes
trajectories-POLICY.svg and coverage.svg. Each is rendered with CairoSVG (Cairo, as browsers
and image viewers draw SVG) and checked: the caption states the report's coverage and sits
outside the clipped map, every label lies on the canvas and is drawn there, and the drawing
fills the canvas (no empty part on the right).

SWARMCTL_BIN: the binary under test. SWARMCTL_FIGURES_OUT: a directory to keep the PNGs in.
"""

import json
import math
import os
import re
import shutil
import subprocess
import xml.etree.ElementTree as ET

import cairosvg
import pytest
from PIL import Image, ImageChops

SWARMCTL = os.environ.get("SWARMCTL_BIN", "swarmctl")
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
SVG = "{http://www.w3.org/2000/svg}"


def run(*args, ok=(0,)):
    p = subprocess.run([SWARMCTL, *args], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode in ok, p.stderr
    return p


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim") / "run"
    # A flight that ends early (exit 1, or 130 when stopped) still writes its report and figure:
    # those are checked here, the flight itself by the Rust tests.
    run("sim", "--speedup", "30", "--quiet", "--run-dir", str(d), ok=(0, 1, 130))
    assert (d / "report.json").is_file() and (d / "trajectory.svg").is_file()
    return d


@pytest.fixture(scope="module")
def eval_plots(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    run("eval", "--episodes", "3", "--policy", "heuristic", "--policy", "heuristic-paper-literal", "--plots", str(d))
    return d


def texts(svg_path):
    """(x, y, font size, anchor, text, clipped) of every <text>, and the viewBox size."""
    root = ET.parse(svg_path).getroot()
    _, _, w, h = (float(v) for v in root.get("viewBox").split())
    default_size = float(root.get("font-size", "12"))
    out = []

    def walk(el, clipped):
        clipped = clipped or el.get("clip-path") is not None
        if el.tag == SVG + "text":
            t = el.get("transform", "")
            angle = float(t[len("rotate("):].split()[0]) if t.startswith("rotate(") else 0.0
            out.append((float(el.get("x")), float(el.get("y")), float(el.get("font-size", default_size)),
                        el.get("text-anchor", "start"), "".join(el.itertext()), clipped, angle))
        for child in el:
            walk(child, clipped)

    walk(root, False)
    return w, h, out


def box(x, y, size, anchor, text, angle):
    """The bounding box (left, top, right, bottom) of a text, rotated by `angle` degrees about
    its anchor point as SVG's rotate(angle x y) does. Width: an upper bound for a sans-serif
    font, 0.6 em per character."""
    tw = len(text) * size * 0.6
    l, r = {"end": (x - tw, x), "middle": (x - tw / 2, x + tw / 2)}.get(anchor, (x, x + tw))
    c, s = math.cos(math.radians(angle)), math.sin(math.radians(angle))
    pts = [(x + (px - x) * c - (py - y) * s, y + (px - x) * s + (py - y) * c) for px in (l, r) for py in (y - size, y + 0.25 * size)]
    return min(p[0] for p in pts), min(p[1] for p in pts), max(p[0] for p in pts), max(p[1] for p in pts)


def render(svg_path, name):
    png = svg_path.with_suffix(".png")
    cairosvg.svg2png(url=str(svg_path), write_to=str(png))
    keep = os.environ.get("SWARMCTL_FIGURES_OUT")
    if keep:
        os.makedirs(keep, exist_ok=True)
        shutil.copy(png, os.path.join(keep, name))
    return Image.open(png).convert("RGB")


def assert_renders_fully(svg_path, name):
    w, h, ts = texts(svg_path)
    im = render(svg_path, name)
    assert im.size == (round(w), round(h)), (im.size, w, h)
    white = Image.new("RGB", im.size, "white")
    left, top, right, bottom = ImageChops.difference(im, white).getbbox()
    assert right >= 0.9 * w, f"{name}: nothing drawn right of x={right} on a {w:.0f} px canvas"
    assert bottom >= 0.85 * h, f"{name}: nothing drawn below y={bottom} on a {h:.0f} px canvas"
    for x, y, size, anchor, text, _, angle in ts:
        l, t, r, b = box(x, y, size, anchor, text, angle)
        assert l >= 0 and r <= w and t >= 0 and b <= h, f"{name}: {text!r} at ({x}, {y}) reaches ({l:.0f}, {t:.0f})-({r:.0f}, {b:.0f}), outside the {w:.0f}x{h:.0f} canvas"
        # The label is drawn: its box holds non-white pixels.
        crop = (max(0, int(l)), max(0, int(t)), min(int(w), int(r) + 1), min(int(h), int(b) + 1))
        assert ImageChops.difference(im.crop(crop), white.crop(crop)).getbbox(), f"{name}: {text!r} is not drawn"
    return ts


def test_the_sim_figure_states_the_reports_coverage_outside_the_clipped_map(sim_run):
    report = json.loads((sim_run / "report.json").read_text())
    caption = f"linked {report['linked_decisions']} of {report['decisions']} decisions ({report['coverage_pct']:.1f}%)"
    _, _, ts = texts(sim_run / "trajectory.svg")
    found = [t for t in ts if t[4] == caption]
    assert found, f"no caption {caption!r} in {[t[4] for t in ts]}"
    assert not found[0][5], "the caption is inside a clipped group: renderers hide it"
    assert any(re.match(r"\d+(\.\d+)? k?m \(map ", t[4]) for t in ts), "no scale bar in metres"


def test_the_sim_figure_renders_with_every_label_on_the_canvas(sim_run):
    ts = assert_renders_fully(sim_run / "trajectory.svg", "sim-trajectory.png")
    assert {"T1", "T2", "A1", "A2", "A3"} <= {t[4] for t in ts}


def test_the_eval_figures_render_with_every_label_on_the_canvas(eval_plots):
    for name in ["trajectories-heuristic.svg", "trajectories-heuristic-paper-literal.svg", "coverage.svg"]:
        assert_renders_fully(eval_plots / name, name.replace(".svg", ".png"))
