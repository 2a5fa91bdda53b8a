"""Writes ``docs/images/feeding-robots.png``: both robots in the feeding scene, rendered with MuJoCo.

    python docs/feeding_robots.py

Needs the feeding extra, the robosuite wheel's models (fetched on first use) and OSMesa
or EGL (see :mod:`alignpref.domains.feeding.rendering`). Each arm is at the start pose
of an episode: the joint angles inverse kinematics finds for its mean spoon start
(``ArmSpec.start_center``) from its seed, as a trajectory's first step is.
"""

from __future__ import annotations

from pathlib import Path

from PIL import Image

from alignpref.domains.feeding import ARMS, load_arm
from alignpref.domains.feeding.rendering import RenderSettings, render_picture

IMAGE = Path(__file__).resolve().parent / "images" / "feeding-robots.png"


def main() -> None:
    poses = {}
    for name, arm in ARMS.items():
        poses[name] = load_arm(name).solve_ik(arm.start_center[None], arm.ik_seed).joint_angles[0]
    picture = render_picture(poses, RenderSettings(width=960, height=640, camera="overview", high_quality=True))
    Image.fromarray(picture).save(IMAGE, optimize=True)
    print(f"wrote {IMAGE}")


if __name__ == "__main__":
    main()
