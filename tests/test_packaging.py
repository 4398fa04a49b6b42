"""What a user gets besides the code: the version in one place, the citation and changelog that
name it, the example studies that `vict-mc examples` copies out, and a README whose commands
are the ones CI runs."""

import re
import subprocess
import sys
import tomllib
from importlib import metadata
from pathlib import Path

import pytest
import yaml

import vict_mc
from vict_mc.cli import main
from vict_mc.design import examples
from vict_mc.design.study import load_study

ROOT = Path(__file__).resolve().parents[1]


def test_the_version_is_the_installed_distributions_and_the_cli_prints_it(capsys):
    assert vict_mc.__version__ == metadata.version("vict-mc")
    assert vict_mc.__version__ == tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["version"]
    with pytest.raises(SystemExit) as done:
        main(["--version"])
    assert done.value.code == 0 and capsys.readouterr().out.strip() == f"vict-mc {vict_mc.__version__}"


def test_the_citation_and_the_changelog_name_this_version_and_the_paper():
    cff = yaml.safe_load((ROOT / "CITATION.cff").read_text())
    assert cff["cff-version"] == "1.2.0" and cff["version"] == vict_mc.__version__ and cff["license"] == "MIT"
    (paper,) = cff["references"]
    assert [a["family-names"] for a in paper["authors"]] == ["Zhai", "Cai"]
    assert (paper["journal"], paper["volume"], paper["issue"], paper["start"], paper["end"], paper["year"]) == (
        "Computers & Structures", 63, 5, 987, 997, 1997)  # fmt: skip
    assert f"## [{vict_mc.__version__}]" in (ROOT / "CHANGELOG.md").read_text()
    assert (ROOT / "LICENSE").read_text().startswith("MIT License")


def test_the_examples_are_every_file_of_studies_and_each_study_validates():
    shipped = examples.files()
    on_disk = sorted(p.relative_to(ROOT / "studies").as_posix() for p in (ROOT / "studies").rglob("*") if p.is_file())
    assert shipped == on_disk and "quickstart.toml" in shipped and "zhai1997/fig05_p2_speed.toml" in shipped
    for name in shipped:
        if name.endswith(".toml"):
            load_study(ROOT / "studies" / name)


def test_vict_mc_examples_copies_them_and_then_refuses_to_overwrite_in_one_line(tmp_path, capsys):
    dest = tmp_path / "mine"
    assert main(["examples", str(dest)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out == [f"{len(examples.files())} example files -> {dest}", f"next: vict-mc run {dest / 'quickstart.toml'}"]
    for name in examples.files():
        assert (dest / name).read_bytes() == (ROOT / "studies" / name).read_bytes()
    (dest / "quickstart.toml").write_text("# mine\n")
    assert main(["examples", str(dest)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "already holds dipped_joint_speed.toml and" in err and "nothing was copied" in err
    assert (dest / "quickstart.toml").read_text() == "# mine\n"  # untouched
    assert not list(dest.rglob(".*.tmp-*"))


def test_a_study_of_identical_instances_gets_a_one_line_warning(tmp_path, capsys):
    study = tmp_path / "q.toml"
    text = (ROOT / "studies" / "quickstart.toml").read_text()
    study.write_text(text.replace('name = "quickstart"', 'name = "q"\ninstances = 3'))
    assert main(["validate", str(study)]) == 0
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and err.startswith(f"vict-mc: warning: {study}: study.instances = 3 but no input")
    assert load_study(ROOT / "studies" / "quickstart.toml").identical_instances_warning() is None  # instances = 1
    assert load_study(ROOT / "studies" / "mc_random_track.toml").identical_instances_warning() is None  # random


def _bash_blocks(text: str) -> list[str]:
    return re.findall(r"```bash\n(.*?)```", text, re.DOTALL)


def test_the_readme_starts_with_the_install_and_run_and_the_test_command_ci_runs():
    readme = (ROOT / "README.md").read_text()
    assert len(readme.splitlines()) <= 160
    run, test = (block.strip() for block in _bash_blocks(readme)[:2])
    assert run.startswith("python3 -m venv .venv && . .venv/bin/activate && pip install -e . && vict-mc run "
                          "studies/quickstart.toml")  # fmt: skip
    ci = (ROOT / ".ci" / "run").read_text()
    assert test.startswith("python3 -m venv .venv") and f"\n{test}\n" in ci  # .ci/run runs it as written


@pytest.mark.slow
def test_the_readmes_first_run_prints_what_the_readme_shows(tmp_path):
    """The README quotes the quickstart's last lines; the run prints them (its time aside)."""
    readme = (ROOT / "README.md").read_text()
    shown = re.search(r"`vict-mc run` ends with.*?```text\n(.*?)```", readme, re.DOTALL).group(1).splitlines()
    (tmp_path / "studies").mkdir()
    (tmp_path / "studies" / "quickstart.toml").write_text((ROOT / "studies" / "quickstart.toml").read_text())
    args = ["run", "studies/quickstart.toml", "--out", "runs/quickstart"]
    done = subprocess.run([sys.executable, "-m", "vict_mc", *args], cwd=tmp_path, capture_output=True, text=True,
                          timeout=600)  # fmt: skip
    assert done.returncode == 0, done.stderr
    printed = done.stdout.strip().splitlines()[-len(shown) :]
    timing = re.compile(r" in \d+\.\d s ")
    assert [timing.sub(" in T s ", line) for line in printed] == [timing.sub(" in T s ", line) for line in shown]
