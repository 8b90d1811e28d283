"""`activescout render`: one RGB-D view of a map from a pose, as two PNG pictures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import typer

from activescout.camera import SKY_DEPTH_M, Intrinsics
from activescout.errors import UserError

#: The camera a view is rendered with when --width, --height, --fov are left out.
CAMERA = Intrinsics()


def parse_pose(text: str) -> np.ndarray:
    """``"x,y,z,yaw,pitch"`` (metres, degrees) -> (5,) array, or UserError."""
    try:
        pose = np.array([float(part) for part in text.split(",")])
    except ValueError:
        pose = np.zeros(0)
    if pose.shape != (5,):
        raise UserError(f"--pose {text!r}: give five numbers x,y,z,yaw_deg,pitch_deg, "
                        f"e.g. --pose=0,0,120,0,-45 (use '=' when x is negative)")
    return pose


def depth_picture(depth_m: np.ndarray) -> np.ndarray:
    """Colour-mapped z-depth (turbo, near = blue, far = red; sky black), (H, W, 3) uint8."""
    from matplotlib import colormaps

    seen = depth_m != SKY_DEPTH_M
    if not seen.any():
        return np.zeros(depth_m.shape + (3,), dtype=np.uint8)
    lo, hi = np.percentile(depth_m[seen], [1, 99])
    scaled = np.clip((depth_m - lo) / max(hi - lo, 1e-6), 0, 1)
    rgb = (colormaps["turbo"](scaled)[..., :3] * 255).astype(np.uint8)
    rgb[~seen] = 0
    return rgb


def render(
    map_name: str = typer.Option(..., "--map", help="Map name (see `activescout maps`)."),
    pose_text: str = typer.Option(
        ..., "--pose", help="Camera pose x,y,z,yaw,pitch (m, deg; yaw 0 = east, 90 = north, "
        "pitch -90 = down). Write --pose=-50,0,80,0,-30 when x is negative."),
    out: Path = typer.Option(
        Path("view.png"), "--out",
        help="RGB picture; the depth picture goes beside it (NAME_depth.png)."),
    targets: int = typer.Option(0, "--targets", help="Place N targets on random free cells."),
    seed: int = typer.Option(0, "--seed", help="Seed of the target placement."),
    width: int = typer.Option(CAMERA.width_px, "--width", help="Image width (px)."),
    height: int = typer.Option(CAMERA.height_px, "--height", help="Image height (px)."),
    fov: float = typer.Option(CAMERA.hfov_deg, "--fov", help="Horizontal field of view (deg)."),
) -> None:
    """Render the view from a pose: RGB to --out, colour-mapped depth beside it."""
    from PIL import Image

    from activescout.maps import load_city
    from activescout.sim import World

    pose = parse_pose(pose_text)
    try:
        intrinsics = Intrinsics(width, height, fov)
    except ValueError as exc:
        raise UserError(f"{exc}; give --width/--height >= 1 and --fov in (0, 180)") from None
    if targets < 0:
        raise UserError(f"--targets {targets}: give a number of targets >= 0")
    try:
        city = load_city(map_name)
    except KeyError as exc:
        raise UserError(exc.args[0]) from None
    try:
        world = World(city, intrinsics)
    except ValueError as exc:
        raise UserError(str(exc)) from None
    free = np.flatnonzero(city.grid.free)
    if targets > len(free):
        raise UserError(f"--targets {targets}: map {map_name!r} has only {len(free)} free cells")
    rng = np.random.default_rng(seed)
    cells = rng.choice(free, size=targets, replace=False)
    world.set_targets(city.grid.points_at(city.scene.target_altitude_m)[cells])
    rgb, depth_m = world.render(pose)  # InvalidPoseError is a UserError: one clear line
    in_view = len(world.detect(pose, rng, detect_prob=1.0)) if targets else 0
    out.parent.mkdir(parents=True, exist_ok=True)
    depth_out = out.with_name(f"{out.stem}_depth{out.suffix or '.png'}")
    Image.fromarray(rgb).save(out)
    Image.fromarray(depth_picture(depth_m)).save(depth_out)
    seen = depth_m[depth_m != SKY_DEPTH_M]
    span = f"depth {seen.min():.1f}-{seen.max():.1f} m" if seen.size else "sky only"
    typer.echo(f"wrote {out} and {depth_out} ({width}x{height}, {span}, "
               f"{in_view} of {targets} targets in view)")


def register(app: typer.Typer) -> None:
    app.command("render")(render)
