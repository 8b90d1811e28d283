"""The package as installed: the CLI is `activescout.cli` (no top-level `cli` package), in an
editable install and in a wheel."""

import importlib.metadata
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

import activescout

REPO = Path(__file__).resolve().parents[1]
IN_CHECKOUT = Path(activescout.__file__).resolve().parent == REPO / "src" / "activescout"


def test_the_entry_point_is_the_cli_inside_the_package():
    (script,) = importlib.metadata.entry_points(group="console_scripts", name="activescout")
    assert script.value == "activescout.cli.main:main"
    assert callable(script.load())


@pytest.mark.skipif(not IN_CHECKOUT, reason="activescout is not installed from this checkout")
def test_an_editable_install_maps_the_cli_folder_and_installs_no_top_level_cli(tmp_path):
    code = ("import importlib.util, activescout.cli.main as m; "
            "print(m.__file__); print(importlib.util.find_spec('cli'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    assert Path(out[0]) == REPO / "cli" / "main.py"
    assert out[1] == "None"


# --- a wheel built from the checkout -------------------------------------------------------


def _source_copy(dest: Path) -> Path:
    """The checkout's tracked and not-ignored files (no built maps, venvs or build/)."""
    listed = subprocess.run(["git", "ls-files", "-z", "--cached", "--others",
                             "--exclude-standard"], cwd=REPO, capture_output=True,
                            check=True).stdout
    for name in filter(None, listed.decode().split("\0")):
        if (REPO / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(REPO / name, dest / name)
    return dest


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    """`pip wheel . --no-deps` of a copy of the checkout (so no build/ is left in it)."""
    if shutil.which("git") is None or not (REPO / ".git").exists():
        pytest.skip("needs the git checkout to copy the sources from")
    root = tmp_path_factory.mktemp("wheel")
    source = _source_copy(root / "source")
    subprocess.run([sys.executable, "-m", "pip", "wheel", str(source), "--no-deps", "-q",
                    "-w", str(root / "dist")], check=True)
    (path,) = (root / "dist").glob("activescout-*.whl")
    return path


@pytest.mark.slow
def test_the_wheel_holds_the_cli_inside_the_package_and_no_top_level_cli(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/RECORD"))
    assert {n.split("/")[0] for n in names} == {"activescout", dist_info}
    assert "activescout/cli/main.py" in names
    entry_points = zipfile.ZipFile(wheel).read(f"{dist_info}/entry_points.txt").decode()
    assert "activescout = activescout.cli.main:main" in entry_points
