"""The MuJoCo model of the feeding scene that pictures are drawn from (no OpenGL needed to build it).

See :mod:`alignpref.domains.feeding.rendering` for what the scene shows. Each arm's
bodies, joints and geoms are prefixed with ``"<arm>/"``; the spoon site of an arm is
``"<arm>/spoon"``. Person, mouth, goal box and floor geoms are named ``person_*``,
``mouth``, ``goal_box`` and ``floor``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np
from numpy.typing import NDArray

from alignpref.domains.feeding.kinematics import N_JOINTS
from alignpref.domains.feeding.models import SPOON_SITE, ModelUnavailableError, robosuite_visual_model_file
from alignpref.domains.feeding.scene import GOAL_BOX, MOUTH, ArmSpec, arm_spec
from alignpref.errors import InvalidInputError

VISUAL_GROUP = 1
"""robosuite's geom group of visual geometry (collision geometry is group 0)."""

GOAL_BOX_GROUP = 2
"""Geom group of the translucent goal box, hidden in segmentation so that it hides nothing behind it."""

MAX_FRAMEBUFFER = 1920
"""Offscreen framebuffer size of the scene model (pixels, both ways)."""

# Where the spoon's handle starts on the last link: the flange, on the link's z axis.
_FLANGE = {"sawyer": (0.0, 0.0, 0.05), "jaco": (0.0, 0.0, -0.03)}
_SPOON_RGBA = (0.78, 0.78, 0.8, 1.0)
_SKIN_RGBA = (0.87, 0.72, 0.6, 1.0)
_CLOTHES_RGBA = (0.35, 0.45, 0.6, 1.0)
_MOUTH_RGBA = (0.85, 0.1, 0.1, 1.0)
_GOAL_BOX_RGBA = (0.2, 0.55, 1.0, 0.12)
_CHAIR_RGBA = (0.25, 0.25, 0.28, 1.0)
_WHEEL_RGBA = (0.15, 0.15, 0.15, 1.0)
_MOUNT_RGBA = (0.4, 0.4, 0.42, 1.0)

# Fixed cameras: (position, point looked at), world frame (m).
_CAMERAS = {
    "approach": ((0.8, -1.5, 1.75), (-0.35, -0.3, 1.12)),
    "overview": ((1.1, -1.75, 1.75), (-0.33, -0.15, 0.8)),
}


@dataclass(frozen=True)
class SceneModel:
    """A compiled scene and where each arm's joints sit in ``qpos``.

    Attributes:
        model: the compiled MuJoCo model.
        arms: the arms in the scene, by name.
        qpos_addresses: per arm, the ``qpos`` indices ``(7,)`` of its joints, base to wrist.
    """

    model: mujoco.MjModel
    arms: tuple[str, ...]
    qpos_addresses: dict[str, NDArray[np.intp]]

    def pose(self, data: mujoco.MjData, arm: str, joint_angles: NDArray[np.float64]) -> None:
        """Set ``arm``'s joints in ``data`` to ``joint_angles`` (7,) and place every body, camera and light."""
        data.qpos[self.qpos_addresses[arm]] = joint_angles
        mujoco.mj_kinematics(self.model, data)
        mujoco.mj_comPos(self.model, data)
        mujoco.mj_camlight(self.model, data)


def _look_at(position: tuple[float, float, float], target: tuple[float, float, float]) -> NDArray[np.float64]:
    """Camera orientation (w, x, y, z) looking from ``position`` at ``target`` with world z up."""
    forward = np.subtract(target, position, dtype=np.float64)
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, (0.0, 0.0, 1.0))
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    # A MuJoCo camera looks along its -z axis with y up.
    matrix = np.column_stack([right, up, -forward])
    quaternion = np.empty(4)
    mujoco.mju_mat2Quat(quaternion, matrix.ravel())
    return quaternion


def _arm_spec(arm: ArmSpec) -> mujoco.MjSpec:
    """``arm``'s robosuite model with only its visual geometry, and a spoon on its last link."""
    path = robosuite_visual_model_file(arm.name)
    try:
        spec = mujoco.MjSpec.from_file(str(path))
    except ValueError as exc:
        raise ModelUnavailableError(f"could not read the {arm.name} model {path}: {exc}") from exc
    for element in [*spec.actuators, *(geom for geom in spec.geoms if geom.group != VISUAL_GROUP)]:
        spec.delete(element)
    # Absolute mesh paths, so that the meshes are found once the arm is attached to the scene.
    folder = Path(path).parent
    for asset in [*spec.meshes, *spec.textures]:
        if asset.file:
            asset.file = str(folder / asset.file)
    last_link = spec.body(arm.last_link)
    if last_link is None:
        raise ModelUnavailableError(f"the {arm.name} model has no body {arm.last_link!r}")
    flange = np.array(_FLANGE[arm.name])
    spoon = np.asarray(arm.spoon_offset)
    last_link.add_geom(
        name="spoon_mount", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.035, 0.015, 0], pos=flange, rgba=_SPOON_RGBA
    )
    last_link.add_geom(
        name="spoon_handle",
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=np.concatenate([flange, spoon]),
        size=[0.006, 0, 0],
        rgba=_SPOON_RGBA,
    )
    last_link.add_geom(
        name="spoon_bowl",
        type=mujoco.mjtGeom.mjGEOM_ELLIPSOID,
        size=[0.02, 0.014, 0.006],
        pos=spoon,
        quat=arm.tool_quaternion,
        rgba=_SPOON_RGBA,
    )
    last_link.add_site(name=SPOON_SITE, pos=spoon, quat=arm.tool_quaternion)
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0
    return spec


def _capsule(body: mujoco.MjsBody, name: str, start: object, end: object, radius: float, rgba: object) -> None:
    body.add_geom(
        name=name,
        type=mujoco.mjtGeom.mjGEOM_CAPSULE,
        fromto=np.concatenate([np.asarray(start, dtype=float), np.asarray(end, dtype=float)]),
        size=[radius, 0, 0],
        rgba=rgba,
    )


def _add_person(world: mujoco.MjsBody) -> None:
    """A person seated in a wheelchair, facing -y, the mouth at :data:`MOUTH`."""
    mouth = np.asarray(MOUTH)
    x, y = mouth[0], mouth[1]
    head = mouth + np.array([0.0, 0.085, 0.06])
    world.add_geom(
        name="person_head", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[0.075, 0.09, 0.115], pos=head, rgba=_SKIN_RGBA
    )
    world.add_geom(
        name="mouth", type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=[0.03, 0.016, 0.017], pos=mouth, rgba=_MOUTH_RGBA
    )
    _capsule(world, "person_neck", head - (0, 0, 0.06), head - (0, -0.01, 0.17), 0.045, _SKIN_RGBA)
    _capsule(world, "person_torso", (x, y + 0.17, 0.7), (x, y + 0.16, 0.93), 0.16, _CLOTHES_RGBA)
    for side in (-1, 1):
        shoulder = (x + side * 0.19, y + 0.15, 1.0)
        _capsule(world, f"person_upper_arm_{side:+d}", shoulder, (x + side * 0.21, y + 0.1, 0.75), 0.045, _CLOTHES_RGBA)
        _capsule(
            world,
            f"person_forearm_{side:+d}",
            (x + side * 0.21, y + 0.1, 0.75),
            (x + side * 0.2, y - 0.15, 0.7),
            0.04,
            _SKIN_RGBA,
        )
        _capsule(
            world,
            f"person_thigh_{side:+d}",
            (x + side * 0.1, y + 0.15, 0.58),
            (x + side * 0.1, y - 0.27, 0.58),
            0.075,
            _CLOTHES_RGBA,
        )
        _capsule(
            world,
            f"person_shin_{side:+d}",
            (x + side * 0.1, y - 0.3, 0.55),
            (x + side * 0.1, y - 0.32, 0.1),
            0.055,
            _CLOTHES_RGBA,
        )
    chair = (x, y + 0.05, 0.0)
    world.add_geom(
        name="chair_seat",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.26, 0.25, 0.03],
        pos=np.add(chair, (0, 0, 0.47)),
        rgba=_CHAIR_RGBA,
    )
    world.add_geom(
        name="chair_back",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        size=[0.26, 0.03, 0.3],
        pos=np.add(chair, (0, 0.33, 0.8)),
        rgba=_CHAIR_RGBA,
    )
    for side in (-1, 1):
        world.add_geom(
            name=f"chair_wheel_{side:+d}",
            type=mujoco.mjtGeom.mjGEOM_CYLINDER,
            size=[0.3, 0.02, 0],
            pos=np.add(chair, (side * 0.3, 0.12, 0.3)),
            quat=[np.sqrt(0.5), 0, np.sqrt(0.5), 0],
            rgba=_WHEEL_RGBA,
        )


def _add_mount(world: mujoco.MjsBody, arm: ArmSpec) -> None:
    """What ``arm`` stands on: a pedestal for the Sawyer, a post on the wheelchair's frame for the Jaco."""
    base = np.asarray(arm.base.position)
    radius = 0.12 if arm.name == "sawyer" else 0.045
    _capsule(world, f"{arm.name}_mount", (base[0], base[1], 0.0), base - (0, 0, radius), radius, _MOUNT_RGBA)


def scene_spec(arms: Sequence[str], *, high_quality: bool = False) -> mujoco.MjSpec:
    """The feeding scene with ``arms`` (names) at their bases; see the module docstring for names.

    ``high_quality`` adds shadows and 4x multisampling (several times slower in software rendering).
    """
    specs = [arm_spec(arm, "arms") for arm in arms]
    if not specs or len({spec.name for spec in specs}) != len(specs):
        raise InvalidInputError("arms", f"expected distinct arm names, got {list(arms)!r}")
    spec = mujoco.MjSpec()
    spec.modelname = "feeding_scene"
    spec.visual.global_.offwidth = MAX_FRAMEBUFFER
    spec.visual.global_.offheight = MAX_FRAMEBUFFER
    spec.visual.quality.shadowsize = 2048 if high_quality else 0
    spec.visual.quality.offsamples = 4 if high_quality else 0
    spec.visual.headlight.ambient = [0.35, 0.35, 0.35]
    spec.visual.headlight.diffuse = [0.45, 0.45, 0.45]
    spec.add_texture(
        name="sky",
        type=mujoco.mjtTexture.mjTEXTURE_SKYBOX,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
        rgb1=[0.93, 0.95, 0.98],
        rgb2=[0.75, 0.8, 0.88],
        width=64,
        height=64,
    )
    spec.add_texture(
        name="floor",
        type=mujoco.mjtTexture.mjTEXTURE_2D,
        builtin=mujoco.mjtBuiltin.mjBUILTIN_CHECKER,
        rgb1=[0.82, 0.82, 0.8],
        rgb2=[0.74, 0.74, 0.72],
        width=256,
        height=256,
    )
    floor_material = spec.add_material(name="floor", texrepeat=[8, 8])
    floor_material.textures[mujoco.mjtTextureRole.mjTEXROLE_RGB] = "floor"
    world = spec.worldbody
    world.add_light(name="key", pos=[0.8, -1.5, 3.0], dir=[-0.3, 0.45, -1.0], diffuse=[0.6, 0.6, 0.6], castshadow=True)
    world.add_geom(name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[3, 3, 0.05], material="floor")
    _add_person(world)
    world.add_geom(
        name="goal_box",
        type=mujoco.mjtGeom.mjGEOM_BOX,
        pos=GOAL_BOX.center,
        size=(GOAL_BOX.high - GOAL_BOX.low) / 2,
        rgba=_GOAL_BOX_RGBA,
        group=GOAL_BOX_GROUP,
    )
    for name, (position, target) in _CAMERAS.items():
        world.add_camera(name=name, pos=position, quat=_look_at(position, target), fovy=45)
    for arm in specs:
        _add_mount(world, arm)
    for geom in spec.geoms:
        geom.contype = 0
        geom.conaffinity = 0
    for arm in specs:
        frame = world.add_frame(pos=arm.base.position, quat=arm.base.quaternion)
        spec.attach(_arm_spec(arm), prefix=f"{arm.name}/", frame=frame)
    return spec


def scene_model(arms: Sequence[str], *, high_quality: bool = False) -> SceneModel:
    """The compiled feeding scene with ``arms``; see :func:`scene_spec`."""
    spec = scene_spec(arms, high_quality=high_quality)
    try:
        model = spec.compile()
    except ValueError as exc:
        raise ModelUnavailableError(f"could not compile the feeding scene with {list(arms)}: {exc}") from exc
    names = tuple(arm_spec(arm).name for arm in arms)
    addresses = {}
    for name in names:
        joints = [model.joint(f"{name}/{joint}") for joint in arm_spec(name).joint_names]
        addresses[name] = np.array([joint.qposadr[0] for joint in joints], dtype=np.intp)
        assert addresses[name].shape == (N_JOINTS,)
    return SceneModel(model, names, addresses)
