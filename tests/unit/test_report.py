"""The report of a real (toy, smoke-profile) results folder: HTML, PDF, missing runs, bad input."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from modbench.cli import main
from modbench.experiments.matrix import load_matrix
from modbench.experiments.runner import run_matrix
from modbench.experiments.store import DONE_FILE, ERROR_FILE
from modbench.reporting.build import build_report

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def smoke_results(tmp_path_factory):
    root = tmp_path_factory.mktemp("smoke")
    matrix = load_matrix("smoke")
    report = run_matrix(matrix, root, workers=2)
    assert len(report.finished) == len(matrix.runs()) and not report.failed
    return root


def test_report_is_self_contained_html_and_a_pdf(smoke_results, tmp_path):
    out = build_report(smoke_results, tmp_path)
    html = out.html.read_text(encoding="utf-8")
    for heading in (
        "Scenario toy-push",
        "Metrics of each arm",
        "Against DDPG+HER",
        "Against the untransferred twin",
        "Aggregates across scenarios",
        "Provenance",
    ):
        assert heading in html
    # the claims table is about the thesis' scenarios only, and the smoke profile has none of them
    assert "Thesis claims vs measured" not in html
    images = re.findall(r'<img (?:class="[a-z]+" )?src="([^"]+)"', html)
    assert len(images) >= 3  # the scenario's curves, the aggregates, the similarity heatmap
    assert all(src.startswith("data:image/png;base64,") for src in images)
    assert not re.search(r'(src|href)="(https?:)?//', html) and "<link" not in html and "url(" not in html
    assert "runs are missing" not in html  # every run is there: no warning
    assert "Jumpstart" in html and "mddpg-from-reach" in html and "ddpg_her-scratch" in html
    assert out.pdf.read_bytes().startswith(b"%PDF")
    # the final policies, seen: a filmstrip per arm whose agent keeps its policy, a note for the others
    strips = re.findall(
        r'<img class="filmstrip" src="data:image/png;base64,[^"]+" alt="filmstrip of ([^"]+)"', html
    )
    assert {"mddpg-from-reach", "ddpg_her-scratch", "finetune"} <= set(strips)
    assert "agent mtl_onehot keeps none" in html.split("The final policies, seen")[1]
    assert out.pdf.read_bytes().count(b"/Subtype /Image") >= 3 + len(strips)
    document = json.loads(out.metrics.read_text())
    rows = document["rows"]
    jumpstart = [
        r
        for r in rows
        if (r["arm"], r["quantity"], r["metric"]) == ("mddpg-from-reach", "reach_object", "jumpstart")
    ]
    assert len(jumpstart) == 1 and jumpstart[0]["n_runs"] == 2
    # 2 seeds: every interval is the range, and says so
    assert (
        jumpstart[0]["interval_label"] == "range (n=2 vs 2)" and jumpstart[0]["against"] == "ddpg_her-scratch"
    )
    assert "range (n=2)" in html and "range (n=2 vs 2)" in html and "95% CI (n=2" not in html
    # the trivial floor of ToyPush, measured once and cached in the results folder
    assert document["floors"] == [
        {"task": "modbench/ToyPush-v0", "floor": 0.0, "resets": 1000, "seed": 0, "error": "",
         "seconds": document["floors"][0]["seconds"], "scenarios": ["toy-push"]}
    ]  # fmt: skip
    assert "Trivial floor" in html and (smoke_results / "floors.json").exists()
    assert any(r["metric"] == "asymptotic_above_floor" for r in rows)


def test_report_compares_an_arm_with_its_twin(smoke_results, tmp_path):
    root = tmp_path / "results"
    shutil.copytree(smoke_results, root)
    manifest = json.loads((root / "matrix.json").read_text())
    for arm in manifest["scenarios"][0]["arms"]:
        if arm["name"] == "mddpg-from-reach":
            arm["twin"] = "finetune"  # any other arm of the scenario will do for the plumbing
    (root / "matrix.json").write_text(json.dumps(manifest))
    out = build_report(root, tmp_path / "report")
    rows = json.loads(out.metrics.read_text())["rows"]
    twin = [r for r in rows if r["metric"] == "jumpstart_vs_twin"]
    assert twin and {(r["arm"], r["against"]) for r in twin} == {("mddpg-from-reach", "finetune")}
    reference = [r for r in rows if r["metric"] == "jumpstart" and r["arm"] == "mddpg-from-reach"]
    assert {r["against"] for r in reference} == {"ddpg_her-scratch"}  # both comparisons are there
    html = out.html.read_text(encoding="utf-8")
    assert "<td>mddpg-from-reach</td><td>finetune</td>" in html


@pytest.mark.skipif(shutil.which("pdftoppm") is None, reason="needs poppler's pdftoppm")
def test_pdf_renders_to_page_images(smoke_results, tmp_path):
    out = build_report(smoke_results, tmp_path)
    subprocess.run(["pdftoppm", "-r", "30", "-png", str(out.pdf), str(tmp_path / "page")], check=True)
    pages = sorted(tmp_path.glob("page*.png"))
    assert len(pages) >= 2 and all(p.stat().st_size > 2000 for p in pages)
    text = subprocess.run(["pdftotext", str(out.pdf), "-"], capture_output=True, text=True, check=True).stdout
    assert "Scenario toy-push" in text and "Jumpstart" in text


def test_missing_and_failed_runs_are_named_not_averaged_away(smoke_results, tmp_path):
    root = tmp_path / "results"
    shutil.copytree(smoke_results, root)
    runs = sorted(p for p in root.iterdir() if p.is_dir() and "mddpg" in p.name)
    expected = len(json.loads((root / "matrix.json").read_text())["runs"])
    shutil.rmtree(runs[0])  # never ran
    (runs[1] / DONE_FILE).unlink()
    (runs[1] / ERROR_FILE).write_text("RuntimeError: the simulator crashed\ntraceback ...\n")
    out = build_report(root, tmp_path / "report")
    html = out.html.read_text(encoding="utf-8")
    assert f"2 of {expected} runs are missing" in html
    assert runs[0].name in html and "not run" in html
    assert runs[1].name in html and "failed: RuntimeError: the simulator crashed" in html
    missing = json.loads(out.metrics.read_text())["missing_runs"]
    assert sorted(m["key"] for m in missing) == sorted([runs[0].name, runs[1].name])
    assert "mddpg-from-reach" not in {r["arm"] for r in json.loads(out.metrics.read_text())["rows"]}


def test_a_folder_whose_runs_all_failed_still_gets_a_report_naming_them(smoke_results, tmp_path):
    root = tmp_path / "results"
    shutil.copytree(smoke_results, root)
    for done in root.glob(f"*/{DONE_FILE}"):
        done.unlink()
    html = build_report(root, tmp_path / "report").html.read_text(encoding="utf-8")
    expected = len(json.loads((root / "matrix.json").read_text())["runs"])
    assert f"{expected} of {expected} runs are missing" in html


def test_report_cli_errors_are_one_line(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "no such results folder" in err
    (tmp_path / "matrix.json").write_text("{not json")
    assert main(["report", str(tmp_path)]) == 2
    assert "matrix.json" in capsys.readouterr().err


def test_regress_refuses_a_bad_reference_before_running(tmp_path, capsys):
    bad = tmp_path / "ref.json"
    bad.write_text(json.dumps({"format": 1, "budget": {"test_episodes": 10}, "rows": [{"metric": "auc"}]}))
    assert (
        main(["regress", "--profile", "smoke", "--reference", str(bad), "--results", str(tmp_path / "r")])
        == 2
    )
    assert "rows must be a list" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()  # nothing ran
    assert main(["regress", "--profile", "smoke", "--reference", str(tmp_path / "none.json")]) == 2
    assert "--update-reference" in capsys.readouterr().err


#: What the page reports of itself once loaded in Chromium at A4 landscape (96 dpi: 1123 px wide):
#: images that did not load, and elements whose right edge passes the page's.
_PAGE_CHECK = """<script>
window.addEventListener("load", () => {
  const width = document.documentElement.clientWidth;
  const broken = [...document.images].filter(i => !i.complete || i.naturalWidth === 0).map(i => i.alt);
  const wide = [...document.querySelectorAll("table, img, p, h1, h2, h3, div")]
    .filter(e => e.getBoundingClientRect().right > width + 1)
    .map(e => e.tagName + ":" + e.textContent.slice(0, 40));
  const out = document.createElement("pre");
  out.id = "page-check";
  const fetched = performance.getEntriesByType("resource").map(e => e.name.split(":")[0]);
  out.textContent = JSON.stringify({images: document.images.length, broken: broken, wide: wide,
                                    fetched: fetched});
  document.body.appendChild(out);
});
</script>"""


#: The browser check's screenshot of the smoke profile's report, for a reader to open.
SCREENSHOT = Path(__file__).resolve().parents[2] / "results" / "browser-check" / "smoke-report.png"


def _chromium(*args: str, tmp_path) -> subprocess.CompletedProcess:
    return subprocess.run(
        ["chromium", "--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run", "--hide-scrollbars",
         f"--user-data-dir={tmp_path / 'ud'}", "--window-size=1123,794", *args],
        check=True, capture_output=True, text=True, timeout=180,
    )  # fmt: skip


@pytest.mark.skipif(
    shutil.which("chromium") is None, reason="needs a headless Chromium (make test installs it)"
)
def test_the_html_in_a_real_browser_loads_everything_from_itself_and_fits_a4_landscape(
    smoke_results, tmp_path
):
    out = build_report(smoke_results, tmp_path / "report")
    html = out.html.read_text(encoding="utf-8")
    assert not re.search(r"""(src|href)=["']?(https?:)?//""", html)  # no external resource named
    checked = tmp_path / "checked.html"
    checked.write_text(html.replace("</body>", _PAGE_CHECK + "</body>"), encoding="utf-8")
    dom = _chromium("--virtual-time-budget=10000", "--dump-dom", checked.as_uri(), tmp_path=tmp_path).stdout
    report = json.loads(
        re.search(r'<pre id="page-check">(.*?)</pre>', dom, re.S).group(1).replace("&quot;", '"')
    )
    assert report["images"] >= 3 and report["broken"] == [], report  # the curves, the aggregate, ...
    assert report["wide"] == [], report  # nothing passes the page's right edge at A4 landscape
    assert set(report["fetched"]) <= {"file", "data"}, report  # the page fetched nothing from outside
    shot = SCREENSHOT  # kept where a reader opens it after make test (results/ is not committed)
    shot.parent.mkdir(parents=True, exist_ok=True)
    _chromium(f"--screenshot={shot}", "--window-size=1123,2400", out.html.as_uri(), tmp_path=tmp_path)
    assert shot.stat().st_size > 20_000  # a page with plots, not a blank one


def test_metric_cells_hold_a_number_an_interval_and_a_mark_notes_said_once(smoke_results, tmp_path):
    """Every cell of the metric tables holds its value, its interval and at most a mark: the note a
    mark stands for is written once, beneath its table."""
    html = build_report(smoke_results, tmp_path).html.read_text(encoding="utf-8")
    assert 'class="note"' not in html
    cells = re.findall(r'<td class="num">(.*?)</td>', html, re.S)
    assert cells
    for cell in cells:
        text = re.sub(r"<sup>[a-z]+</sup>|<span class=\"ci(-inline)?\">[^<]*</span>", "", cell).strip()
        assert len(text) <= 20 and "<" not in text, cell
    assert 'class="footnotes"' in html and "<sup>a</sup>" in html


def test_a_failed_render_leaves_the_previous_report_as_it_was(smoke_results, tmp_path, monkeypatch):
    import modbench.reporting.build

    root = tmp_path / "results"
    shutil.copytree(smoke_results, root)
    old = build_report(root)  # the older report, in the results folder (the default output folder)
    before = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in (old.html, old.pdf, old.metrics)}
    entries = sorted(p.name for p in root.iterdir())

    def failing_pdf(html: str, path) -> None:
        path.write_bytes(b"%PDF half a document")
        raise RuntimeError("the PDF renderer crashed")

    monkeypatch.setattr(modbench.reporting.build, "_write_pdf", failing_pdf)
    with pytest.raises(RuntimeError, match="the PDF renderer crashed"):
        build_report(root)
    after = {p.name: (p.read_bytes(), p.stat().st_mtime_ns) for p in (old.html, old.pdf, old.metrics)}
    assert after == before  # the three old files, untouched
    assert sorted(p.name for p in root.iterdir()) == entries  # no temporary file or folder left


def test_a_report_killed_part_way_leaves_nothing_behind_the_next_one(smoke_results, tmp_path):
    """A report killed while rendering (SIGKILL: no cleanup) leaves its temporary folder; the next
    report removes it, and leaves the folder of a report still being written by a live process."""
    root = tmp_path / "results"
    shutil.copytree(smoke_results, root)
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    killed = root / f".report-{dead.pid}-abcd.tmp"
    killed.mkdir()
    (killed / "report.html").write_text("half")
    live = root / f".report-{os.getpid()}-efgh.tmp"
    live.mkdir()
    build_report(root)
    assert not killed.exists() and live.exists()
