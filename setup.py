"""What pyproject.toml cannot say: the example studies (the repository's ``studies/``, every
file in it) ship inside the package as ``vict_mc.examples``, which ``vict-mc examples DIR``
copies out. All the project's metadata is in pyproject.toml."""

from pathlib import Path

from setuptools import find_packages, setup

STUDIES = Path(__file__).parent / "studies"
EXAMPLES = sorted(
    p.relative_to(STUDIES).as_posix()
    for p in STUDIES.rglob("*")
    if p.is_file() and not any(part.startswith((".", "__")) for part in p.relative_to(STUDIES).parts)
)

setup(
    packages=[*find_packages(include=["vict_mc", "vict_mc.*"]), "vict_mc.examples"],
    package_dir={"vict_mc.examples": "studies"},
    package_data={"vict_mc.examples": EXAMPLES},
)
