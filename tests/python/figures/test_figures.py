"""The figures a person looks at first, rendered to PNG as a viewer would show them.

`swarmctl sim` writes trajectory.svg into its run directory; `swarmctl eval --plots` writes
trajectories-POLICY.svg and coverage.svg. Each is rendered with CairoSVG (Cairo, as browsers
and image viewers draw SVG) and checked: the caption states the report's coverage and sits
outside the clipped map, every label lies on the canvas and is drawn there, and the drawing
fills the canvas (no empty part on the right).

SWARMCTL_BIN: the binary under test. SWARMCTL_FIGURES_OUT: a directory to keep the PNGs in.
"""

import json
import os
import shutil
import subprocess
import xml.etree.ElementTree as ET

import cairosvg
import pytest
from PIL import Image, ImageChops

SWARMCTL = os.environ.get("SWARMCTL_BIN", "swarmctl")
REPO = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
SVG = "{http://www.w3.org/2000/svg}"


def run(*args):
    p = subprocess.run([SWARMCTL, *args], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr
    return p


@pytest.fixture(scope="module")
def sim_run(tmp_path_factory):
    d = tmp_path_factory.mktemp("sim") / "run"
    run("sim", "--speedup", "30", "--quiet", "--run-dir", str(d))
    return d


@pytest.fixture(scope="module")
def eval_plots(tmp_path_factory):
    d = tmp_path_factory.mktemp("plots")
    run("eval", "--episodes", "3", "--policy", "heuristic", "--policy", "hold", "--plots", str(d))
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
            out.append((float(el.get("x")), float(el.get("y")), float(el.get("font-size", default_size)),
                        el.get("text-anchor", "start"), "".join(el.itertext()), clipped))
        for child in el:
            walk(child, clipped)

    walk(root, False)
    return w, h, out


def extent(x, size, anchor, text):
    # An upper bound of the text's width in a sans-serif font: 0.6 em per character.
    tw = len(text) * size * 0.6
    return {"end": (x - tw, x), "middle": (x - tw / 2, x + tw / 2)}.get(anchor, (x, x + tw))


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
    for x, y, size, anchor, text, _ in ts:
        l, r = extent(x, size, anchor, text)
        assert l >= 0 and r <= w and y - size >= 0 and y <= h, f"{name}: {text!r} at ({x}, {y}) leaves the {w}x{h} canvas"
        # The label is drawn: its box holds non-white pixels.
        box = (max(0, int(l)), max(0, int(y - size)), min(int(w), int(r) + 1), min(int(h), int(y + 3)))
        assert ImageChops.difference(im.crop(box), white.crop(box)).getbbox(), f"{name}: {text!r} is not drawn"
    return ts


def test_the_sim_figure_states_the_reports_coverage_outside_the_clipped_map(sim_run):
    report = json.loads((sim_run / "report.json").read_text())
    caption = f"linked {report['linked_decisions']} of {report['decisions']} decisions ({report['coverage_pct']:.1f}%)"
    _, _, ts = texts(sim_run / "trajectory.svg")
    found = [t for t in ts if t[4] == caption]
    assert found, f"no caption {caption!r} in {[t[4] for t in ts]}"
    assert not found[0][5], "the caption is inside a clipped group: renderers hide it"
    assert any(t[4].endswith(" m)") and " m (map " in t[4] for t in ts), "no scale bar in metres"


def test_the_sim_figure_renders_with_every_label_on_the_canvas(sim_run):
    ts = assert_renders_fully(sim_run / "trajectory.svg", "sim-trajectory.png")
    assert {"T1", "T2", "A1", "A2", "A3"} <= {t[4] for t in ts}


def test_the_eval_figures_render_with_every_label_on_the_canvas(eval_plots):
    for name in ["trajectories-heuristic.svg", "trajectories-hold.svg", "coverage.svg"]:
        assert_renders_fully(eval_plots / name, name.replace(".svg", ".png"))
