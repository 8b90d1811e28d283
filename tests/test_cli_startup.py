"""The command line starts light: its entry point and every command's --help load none of
the heavy libraries (the mesh, the renderer, the NeRF); a command imports them on use."""

import json
import subprocess
import sys

HEAVY = ("trimesh", "torch", "pyrender")
COMMANDS = ("run", "sweep", "report", "view", "maps", "fetch-map", "recover", "render",
            "nerf-fit")

# In a fresh interpreter: the installed entry point (pyproject [project.scripts]
# activescout = "activescout.cli.main:main"), then --help of the root and every command.
PROBE = """
import json, sys
from typer.testing import CliRunner
import activescout.cli.main as entry
loaded = {"import": sorted(m for m in HEAVY if m in sys.modules)}
for args in [["--help"], *([c, "--help"] for c in COMMANDS)]:
    result = CliRunner().invoke(entry.app, args)
    assert result.exit_code == 0, (args, result.output)
loaded["help"] = sorted(m for m in HEAVY if m in sys.modules)
print(json.dumps(loaded))
"""


def test_the_entry_point_and_every_help_load_no_heavy_library():
    code = f"HEAVY = {HEAVY!r}\nCOMMANDS = {COMMANDS!r}\n{PROBE}"
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                          timeout=120)
    assert done.returncode == 0, done.stderr[-2000:]
    assert json.loads(done.stdout.strip().splitlines()[-1]) == {"import": [], "help": []}


def test_fetch_map_takes_the_pipelines_area_limit_by_default(cli):
    """The default --max-area-km2 (which its help shows) is the pipeline's limit, and a
    --bbox without the option is held to it (refused before any download)."""
    from activescout.cli import fetch_map
    from activescout.maps.pipeline import MAX_AREA_KM2

    assert fetch_map.MAX_AREA_KM2 == MAX_AREA_KM2
    code, err = cli("fetch-map", "--bbox", "39.9,-75.3,40.1,-75.0", "--name", "big")
    assert code == 2
    assert len(err) == 1 and f"more than the limit of {MAX_AREA_KM2:g} km^2" in err[0]
