"""The package as installed: the CLI is `activescout.cli` (no top-level `cli` package), the
bundled maps ship inside the package, built maps go where maps/README.md says, and a wheel
installed into a fresh virtual environment runs from a folder outside the checkout."""

import importlib.metadata
import os
import shutil
import site
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import pytest

import activescout
from activescout.errors import UserError
from activescout.maps import store

REPO = Path(__file__).resolve().parents[1]
IN_CHECKOUT = Path(activescout.__file__).resolve().parent == REPO / "src" / "activescout"
BUNDLED = ("philly_cc.osm.pbf", "nyc_stuy.osm.pbf", "scenes.toml", "README.md")


def test_the_entry_point_is_the_cli_inside_the_package():
    (script,) = importlib.metadata.entry_points(group="console_scripts", name="activescout")
    assert script.value == "activescout.cli.main:main"
    assert callable(script.load())


@pytest.mark.skipif(not IN_CHECKOUT, reason="activescout is not installed from this checkout")
def test_an_editable_install_maps_the_cli_folder_and_installs_no_top_level_cli(tmp_path):
    code = ("import importlib.util as u; "
            "print(u.find_spec('activescout.cli.main').origin); print(u.find_spec('cli'))")
    out = subprocess.run([sys.executable, "-c", code], cwd=tmp_path, capture_output=True,
                         text=True, check=True).stdout.split("\n")
    assert Path(out[0]) == REPO / "cli" / "main.py"
    assert out[1] == "None"


def test_built_maps_go_to_the_env_folder_else_the_checkout_else_the_user_cache(
        monkeypatch, tmp_path):
    monkeypatch.delenv(store.MAPS_ENV, raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "cache"))
    assert store.user_maps_dir() == tmp_path / "cache" / "activescout" / "maps"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert store.user_maps_dir() == Path.home() / ".cache" / "activescout" / "maps"
    if IN_CHECKOUT:
        assert store.maps_dir() == REPO / "maps" == store.bundled_dir()
    monkeypatch.setenv(store.MAPS_ENV, str(tmp_path / "mine"))
    assert store.maps_dir() == tmp_path / "mine"


def test_a_maps_folder_without_a_scene_table_still_offers_the_bundled_scenes(
        monkeypatch, tmp_path):
    monkeypatch.setenv(store.MAPS_ENV, str(tmp_path / "empty"))
    assert {"philly_cc", "nyc_stuy"} <= set(store.available_maps())
    assert store.bundled_dir() != tmp_path / "empty"
    assert all((store.bundled_dir() / name).is_file() for name in BUNDLED)
    assert store.needs_build("philly_cc")


def test_an_unwritable_maps_folder_is_one_clear_line_and_builds_nothing(
        monkeypatch, tmp_path, capsys):
    from activescout.cli.main import main

    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setenv(store.MAPS_ENV, str(blocker / "maps"))
    monkeypatch.setattr(sys, "argv", ["activescout", "fetch-map", "philly_cc"])
    with pytest.raises(SystemExit) as info:
        main()
    assert info.value.code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: cannot write built maps to {blocker}")
    assert err[0].endswith(f"set ${store.MAPS_ENV} to a writable folder")
    assert list(tmp_path.iterdir()) == [blocker]
    with pytest.raises(UserError, match="cannot write built maps"):
        store.writable_maps_dir()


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
def test_the_wheel_holds_the_cli_and_the_bundled_maps_and_no_top_level_cli(wheel):
    names = zipfile.ZipFile(wheel).namelist()
    dist_info = next(n.split("/")[0] for n in names if n.endswith(".dist-info/RECORD"))
    assert {n.split("/")[0] for n in names} == {"activescout", dist_info}
    assert "activescout/cli/main.py" in names
    assert {f"activescout/_bundled_maps/{name}" for name in BUNDLED} <= set(names)
    assert not [n for n in names if n.startswith("activescout/_bundled_maps/")
                and n.count("/") > 2]  # no built maps
    entry_points = zipfile.ZipFile(wheel).read(f"{dist_info}/entry_points.txt").decode()
    assert "activescout = activescout.cli.main:main" in entry_points


def _venv_over_this_environment(folder: Path) -> Path:
    """A fresh virtual environment that sees this environment's packages (the dependencies),
    not its activescout: `--system-site-packages`, plus a .pth of this environment's
    site-packages for when it is itself a virtual environment (whose packages
    `--system-site-packages` does not see). The .pth files in those folders, an editable
    install's among them, are not run."""
    subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(folder)],
                   check=True)
    python = folder / "bin" / "python"
    purelib = subprocess.run([python, "-c", "import sysconfig; "
                              "print(sysconfig.get_paths()['purelib'])"],
                             capture_output=True, text=True, check=True).stdout.strip()
    ours = {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"],
            *site.getsitepackages()}
    Path(purelib, "_test_environment.pth").write_text("\n".join(sorted(ours)) + "\n")
    return python


@pytest.fixture(scope="module")
def installed(wheel, tmp_path_factory):
    """The wheel installed into a fresh virtual environment: (its bin folder, an environment
    without $ACTIVESCOUT_MAPS_DIR and with a temporary user cache, a working folder outside
    the checkout)."""
    root = tmp_path_factory.mktemp("venv")
    python = _venv_over_this_environment(root / "venv")
    subprocess.run([python, "-m", "pip", "install", "-q", "--no-deps", "--no-index",
                    "--force-reinstall", str(wheel)], check=True, capture_output=True)
    env = {k: v for k, v in os.environ.items() if k not in (store.MAPS_ENV, "PYTHONPATH")}
    env["XDG_CACHE_HOME"] = str(root / "cache")
    (root / "elsewhere").mkdir()
    return python.parent, env, root / "elsewhere"


@pytest.mark.slow
def test_the_installed_wheel_lists_and_loads_the_bundled_maps_outside_the_checkout(installed):
    bin_dir, env, cwd = installed
    listing = subprocess.run([bin_dir / "activescout", "maps"], cwd=cwd, env=env,
                             capture_output=True, text=True, check=True).stdout
    rows = {line.split()[1]: line for line in listing.splitlines() if "yes" in line}
    assert set(rows) == {"philly_cc", "nyc_stuy"} and "Center City" in rows["philly_cc"]
    code = ("import importlib.util, activescout; from activescout.maps import store; "
            "print(activescout.__file__); print(store.maps_dir()); print(store.bundled_dir()); "
            "print(store.bundled_scenes()['philly_cc'].origin_lat); "
            "print(importlib.util.find_spec('cli'))")
    out = subprocess.run([bin_dir / "python", "-c", code], cwd=cwd, env=env,
                         capture_output=True, text=True, check=True).stdout.split("\n")
    package = Path(out[0]).parent
    assert REPO not in package.resolve().parents
    assert Path(out[1]) == Path(env["XDG_CACHE_HOME"]) / "activescout" / "maps"
    assert Path(out[2]) == package / "_bundled_maps"
    assert float(out[3]) == pytest.approx(39.95175)
    assert out[4] == "None"


@pytest.mark.slow
def test_the_installed_wheel_runs_an_episode_on_a_bundled_map(installed):
    bin_dir, env, cwd = installed
    run = subprocess.run(
        [bin_dir / "activescout", "run", "--policy", "gt-mi", "--planning-steps", "1",
         "--no-images", "--survey-images", "3", "--control-steps", "11", "--candidates", "3",
         "--particles", "2", "--run-dir", "run"],
        cwd=cwd, env=env, capture_output=True, text=True)
    assert run.returncode == 0, run.stderr[-2000:]
    assert (cwd / "run" / "metrics.csv").is_file()
    built = Path(env["XDG_CACHE_HOME"]) / "activescout" / "maps" / "philly_cc"
    assert (built / "meta.json").is_file()
    assert not (cwd / "maps").exists() and not (cwd / "runs").exists()
