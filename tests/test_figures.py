"""Figure sets: every study of a folder run and drawn, in the house style."""

import re
import textwrap

import matplotlib.image as mpimg
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from vict_mc import cli
from vict_mc.design.schema import WIDTHS
from vict_mc.design.study import StudyError, load_study
from vict_mc.reporting import figcheck, labels, style
from vict_mc.reporting.figures import figure_set

SWEEP = """
[study]
name = "fig-sweep"
[vehicle]
preset = "C62A"
[track]
preset = "zhai1997"
[solver]
margin_m = 3.0
[[irregularity]]
kind = "dipped_joint"
angle_rad = 0.02
position_m = 1.0
[sweep]
"vehicle.speed_kmh" = [40, 80]
[report]
figure = "sweep"
x = "vehicle.speed_kmh"
y = ["p1_kN", "p2_kN"]
caption = "P1 and P2 vs speed"
"""

HIST = SWEEP.replace('name = "fig-sweep"', 'name = "fig-hist"').replace(
    '[report]\nfigure = "sweep"\nx = "vehicle.speed_kmh"\ny = ["p1_kN", "p2_kN"]',
    '[histories]\nenabled = true\n[report]\nfigure = "histories"\nchannel = "force_w1_kN"\nwindow_ms = [-2.0, 10.0]',
)


def test_figure_set_writes_every_file(tmp_path):
    folder = tmp_path / "studies"
    folder.mkdir()
    (folder / "a.toml").write_text(textwrap.dedent(SWEEP))
    (folder / "b.toml").write_text(textwrap.dedent(HIST))
    out = tmp_path / "out"
    readme = figure_set(folder, out, progress=lambda s: None)
    for name in ("fig-sweep", "fig-hist"):
        for ext in (".png", ".pdf", ".csv"):
            assert (out / f"{name}{ext}").stat().st_size > 0
        img = mpimg.imread(out / f"{name}.png")
        assert img.shape[1] == int(style.SINGLE_COLUMN * 300)  # 300 dpi at one column, not cropped
        assert (out / f"{name}.pdf").read_bytes().startswith(b"%PDF")
        assert figcheck.check_file(out / f"{name}.png") == [], name
    text = readme.read_text()
    assert "![fig-sweep](fig-sweep.png)" in text and text.count("**Here:**") == 2
    assert "P1 force rises monotonically" in text and "kN" in text
    assert text.startswith(f"# Figures of `{folder}`") and "Zhai" not in text and "**Stated:**" not in text


def test_a_figure_folder_brings_its_own_intro_notes_claims_and_summaries(tmp_path):
    """The package holds no paper's text: a folder's figures_intro.md and figures_notes.md frame
    the README, a study's [report] claim is quoted, and its summary picks the numbers."""
    folder = tmp_path / "studies"
    folder.mkdir()
    (folder / "figures_intro.md").write_text("# My paper's figures\n\nAs in my paper.\n")
    (folder / "figures_notes.md").write_text("## Notes\n\nWhat differs.\n")
    extra = 'claim = "P1 doubles"\nsummary = ["change", "minimum"]'
    study = SWEEP.replace('caption = "P1 and P2 vs speed"', f'caption = "P1 and P2 vs speed"\n{extra}')
    (folder / "a.toml").write_text(textwrap.dedent(study))
    text = figure_set(folder, tmp_path / "out", progress=lambda s: None).read_text()
    assert text.startswith("# My paper's figures") and text.rstrip().endswith("What differs.")
    assert "- **Stated:** P1 doubles" in text
    assert "From speed = 40 km/h to 80 km/h: P1 force changes by" in text
    assert "P2 force is lowest at speed = 40 km/h" in text


def test_a_misspelt_figure_summary_is_refused_naming_the_key(tmp_path):
    path = tmp_path / "a.toml"
    path.write_text(textwrap.dedent(SWEEP.replace('caption = "P1 and P2 vs speed"', 'summary = "crosing"')))
    with pytest.raises(StudyError, match=r"report\.summary\[0\].*did you mean 'crossing'"):
        load_study(path)


def test_figures_restart_runs_the_studies_again(tmp_path):
    """`vict-mc figures --restart` does not resume the runs of an earlier figure set (they would
    keep the numbers of the code that made them)."""
    folder = tmp_path / "studies"
    folder.mkdir()
    (folder / "a.toml").write_text(textwrap.dedent(SWEEP))
    out = tmp_path / "out"
    figure_set(folder, out, progress=lambda s: None)
    part = next((out / "runs" / "fig-sweep" / "instances.parquet").iterdir())
    table = pq.read_table(part)
    doctored = table.set_column(table.schema.get_field_index("p1_kN"), "p1_kN", pa.array([0.0] * len(table)))
    pq.write_table(doctored.replace_schema_metadata(table.schema.metadata), part)
    assert cli.main(["figures", str(folder), "--out", str(out)]) == 0  # resumes: the doctored run
    assert (pd.read_csv(out / "fig-sweep.csv")["p1_kN_mean"] == 0).all()
    assert cli.main(["figures", str(folder), "--out", str(out), "--restart"]) == 0
    assert (pd.read_csv(out / "fig-sweep.csv")["p1_kN_mean"] > 100).all()


def test_labels_carry_units():
    assert style.label("p2_kN") == "P2 force [kN]"
    assert style.label("vehicle.speed_kmh") == "speed [km/h]"
    assert style.label("vehicle.0.speed_kmh") == "speed [km/h]"  # a train: its first car's speed is the train's
    assert style.label("rail_deflection_max_mm") == "peak rail deflection [mm]"
    assert style.label("track.Kp") == "pad stiffness [MN/m]"
    assert labels.quantity("track.Kp").value(1.2e8) == pytest.approx(120.0)


KINDS = {"dipped_joint": "dip angle 2α [mrad]", "step_joint": "step height [mm]",
         "corrugation": "corrugation wavelength [m]", "random_profile": "track profile SD [mm]"}  # fmt: skip


def test_every_input_and_column_has_one_label_with_a_unit_and_no_raw_key():
    """Every numeric key of the study file (the reference's list), selections and irregularities
    by kind, every metric, the governing sleeper's and supports' columns and the history channels:
    a label with a unit in brackets, no dotted key or snake_case name in it, and the SI unit its
    docstring states shown as the registry says (stiffness in MN/m, angles in mrad, ...)."""
    from vict_mc.design import study_reference
    from vict_mc.engine.metrics import METRIC_COLUMNS
    from vict_mc.running.tables import GOVERNING

    keys = []
    for k in study_reference.all_keys():
        unit = re.search(r"(?<![\[`])\[([^\]\[`]+)\](?!\])", k.text)  # "[N/m]", not "[[vehicle]]"
        if not unit or k.type not in ("float", "float | None") or k.section.startswith(("solver", "metrics", "hist")):
            continue
        section = k.section
        if section.startswith("irregularity ("):
            kind = section[len("irregularity (") : -1]
            keys.append((f"irregularity.0.{k.name}", (kind,), unit.group(1)))
        else:
            keys.append((f"{section}.{k.name}", (), unit.group(1)))
    assert len(keys) > 40
    for key, kinds, si in keys:
        q = labels._lookup(key, kinds, "instances")
        assert q.unit and not figcheck.RAW_KEY.search(q.name), (key, q)
        shown = labels.DISPLAY.get(si, (si, 1.0))
        assert (q.unit, q.scale) in (shown, ("mm", 1e3), ("count", 1.0)), (key, si, q)
    columns = [c for c in METRIC_COLUMNS if c not in ("impact_wheel", "impact_passages")]
    columns += ["p1_w3_kN", "track.damaged_fastenings.count", "track.voided_sleepers.count", "track.Kp_mean_N_m",
                "track.n_damaged", "irregularity.1.d1_sd_mm", GOVERNING + "Kp_N_m", GOVERNING + "voided"]  # fmt: skip
    for c in columns:
        assert labels.quantity(c).unit and not figcheck.RAW_KEY.search(labels.quantity(c).name), c
    for c in ("rail_acc_m_s2_p0", "carbody_acc_m_s2", "rail_disp_m_p1", "force_w2_kN", "t_s"):
        q = labels.quantity(c, table="histories")
        assert q.unit in ("g", "mm", "kN", "ms") and not figcheck.RAW_KEY.search(q.name), c
    assert labels.quantity("rail_acc_m_s2_p0", table="histories").scale == pytest.approx(1 / 9.81)  # in g
    for kind, text in KINDS.items():
        key = {"dipped_joint": "angle_rad", "step_joint": "height_m", "corrugation": "wavelength_m",
               "random_profile": "sd_mm"}[kind]  # fmt: skip
        assert labels._lookup(f"irregularity.0.{key}", (kind,), "instances").label == text


def _old_fig5(stem):
    """Fig. 5 as it was drawn before the registry: palette order (P2 first, so blue), a raw key
    on the x axis, no unit on the y axis, and two more lines in a panel without a legend."""
    import matplotlib.pyplot as plt

    with style.figure(ncols=2) as (fig, (a, b)):
        a.plot([40, 80], [136, 169], "o-", color=style.OKABE_ITO[0], label="P2")
        a.plot([40, 80], [151, 201], "o-", color=style.OKABE_ITO[1], label="P1")
        a.set_xlabel("irregularity.0.angle_rad")
        a.set_ylabel("force")
        a.legend()
        b.plot([0, 1], [1, 2], "-")
        b.plot([0, 1], [1, 1.5], "--")
        b.set_xlabel("time [ms]")
        b.set_ylabel("track.Kp [N/m]")
        style.save(fig, stem)
    plt.close("all")


def test_the_figure_check_fails_on_a_figure_drawn_the_old_way(tmp_path):
    _old_fig5(tmp_path / "old")
    problems = "\n".join(figcheck.check_file(tmp_path / "old.png"))
    assert "raw key 'irregularity.0.angle_rad'" in problems and "raw key 'track.Kp'" in problems
    assert "label 'force' has no unit" in problems
    assert "P1 force drawn in #d55e00" in problems and "P2 force drawn in #0072b2" in problems
    assert "axes 2: line style '--' with marker 'None' has no legend entry" in problems
    # and a PNG made elsewhere carries no description: the check says so
    import matplotlib.pyplot as plt

    fig = plt.figure()
    fig.savefig(tmp_path / "foreign.png")
    assert figcheck.check_file(tmp_path / "foreign.png") == ["foreign.png: no figure description (not written by "
                                                             "vict_mc.reporting.style.save)"]  # fmt: skip


def test_publication_figures_are_vector_pdfs_at_the_column_width_with_fonts_embedded(tmp_path):
    """`vict-mc figures` writes beside each PNG a PDF of exactly the column width of [report]
    width (90 mm single, 190 mm double: Elsevier's artwork sizes), its text in embedded TrueType
    fonts (Type 42: editable, what publishers ask for), not Type 3 bitmaps."""
    folder = tmp_path / "studies"
    folder.mkdir()
    (folder / "a.toml").write_text(textwrap.dedent(SWEEP))
    (folder / "b.toml").write_text(textwrap.dedent(SWEEP.replace('name = "fig-sweep"', 'name = "wide"')
                                                   + 'width = "double"\n'))  # fmt: skip
    figure_set(folder, tmp_path / "out", progress=lambda s: None)
    for name, mm in (("fig-sweep", 90), ("wide", 190)):
        pdf = (tmp_path / "out" / f"{name}.pdf").read_bytes()
        box = [float(v) for v in re.search(rb"/MediaBox \[([^\]]*)\]", pdf).group(1).split()]
        assert box[2] - box[0] == pytest.approx(mm / 25.4 * 72, abs=0.01), name
        assert b"/FontFile2" in pdf and b"/Subtype /Type3" not in pdf, name
    assert set(style.WIDTHS) == set(WIDTHS)


def test_a_bad_figure_width_is_refused_naming_the_key(tmp_path):
    path = tmp_path / "a.toml"
    path.write_text(textwrap.dedent(SWEEP) + 'width = "triple"\n')
    with pytest.raises(StudyError, match=r"report\.width.*'single', 'one-and-a-half', 'double'"):
        load_study(path)
