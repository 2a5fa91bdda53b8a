"""Obtaining and compiling the real Sawyer and Jaco (j2s7s300) kinematic models.

The models are the MuJoCo MJCF files that ship inside the ``robosuite`` 1.5.2 wheel
(MIT License, robosuite authors; the Sawyer description derives from Rethink
Robotics' ``sawyer_description``, the Jaco from Kinova's ``kinova_description``).
robosuite itself is never installed or imported: on first use the wheel is fetched
from PyPI (about 157 MB, checked against its pinned SHA-256), the two ``robot.xml``
files, the mesh files they reference (Sawyer: OBJ, Jaco: STL) and robosuite's license
are copied into ``cache_dir("models", "robosuite-1.5.2")`` and the wheel is deleted.
Offline, point ``$ALIGNPREF_ROBOSUITE_WHEEL`` at a copy of the wheel, for example one
obtained with ``pip download robosuite==1.5.2 --no-deps``. A cache made before the
meshes were kept holds only the ``robot.xml`` files: :func:`robosuite_visual_model_file`
then obtains the wheel once more for the meshes (the ``robot.xml`` files it rewrites are
byte for byte the same, the wheel being pinned).

The kinematic model (:func:`compile_arm_model`) can also be compiled from a URDF of the
arm (MuJoCo reads URDF), which is how the tests use Assistive Gym's kinematics-only URDFs.
Either way, visual and collision geometry is dropped: only the kinematic tree and joint
limits are kept, and a site is added at the spoon point. The meshes serve only the
pictures (:mod:`alignpref.domains.feeding.rendering`), never the kinematics.
"""

from __future__ import annotations

import hashlib
import logging
import os
import posixpath
import shutil
import tempfile
import urllib.request
import zipfile
from pathlib import Path
from xml.etree import ElementTree

import mujoco

from alignpref.cache import cache_dir
from alignpref.domains.feeding.scene import ArmSpec, arm_spec
from alignpref.errors import AlignprefError

ROBOSUITE_VERSION = "1.5.2"
ROBOSUITE_WHEEL_NAME = f"robosuite-{ROBOSUITE_VERSION}-py3-none-any.whl"
ROBOSUITE_WHEEL_URL = (
    "https://files.pythonhosted.org/packages/c8/54/3c0940c92d381eb5837cd29bf2c9fbf0a9dff313a2b2779e3902665276b3/"
    + ROBOSUITE_WHEEL_NAME
)
ROBOSUITE_WHEEL_SHA256 = "b9e02df55de8949739de6ba1d196d2ba59cf33c51a76efcfbe5c2f73cdcf99ce"
WHEEL_ENV_VAR = "ALIGNPREF_ROBOSUITE_WHEEL"
"""Environment variable naming a local copy of the robosuite wheel (used instead of downloading)."""

ROBOSUITE_MEMBERS = {
    "sawyer": "robosuite/models/assets/robots/sawyer/robot.xml",
    "jaco": "robosuite/models/assets/robots/jaco/robot.xml",
}
"""Where each arm's MJCF sits inside the wheel."""
_LICENSE_MEMBER = f"robosuite-{ROBOSUITE_VERSION}.dist-info/licenses/LICENSE"

SPOON_SITE = "spoon"

_log = logging.getLogger(__name__)


class ModelUnavailableError(AlignprefError, OSError):
    """A robot model could not be obtained (download failed, wrong checksum, unreadable file)."""


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with path.open("rb") as stream:
        for block in iter(lambda: stream.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


_ASSET_DIRECTORIES = {"mesh": "meshdir", "texture": "texturedir", "hfield": "assetdir", "skin": "assetdir"}


def asset_files(model_xml: str) -> list[str]:
    """Paths (relative to the model file, ``/``-separated) of the asset files an MJCF model references.

    Mesh, texture, height-field and skin files, with the compiler's ``meshdir``,
    ``texturedir`` and ``assetdir`` applied as MuJoCo applies them; no duplicates, in order.
    """
    try:
        root = ElementTree.fromstring(model_xml)
    except ElementTree.ParseError as exc:
        raise ModelUnavailableError(f"the model is not readable XML: {exc}") from exc
    compiler = root.find("compiler")
    directories = {} if compiler is None else compiler.attrib
    files: list[str] = []
    for asset in root.iter("asset"):
        for element in asset:
            name = element.attrib.get("file")
            if element.tag not in _ASSET_DIRECTORIES or not name:
                continue
            folder = directories.get(_ASSET_DIRECTORIES[element.tag]) or directories.get("assetdir", "")
            relative = posixpath.normpath(posixpath.join(folder, name))
            if relative.startswith("../") or posixpath.isabs(relative):
                raise ModelUnavailableError(f"the model references a file outside its folder: {name!r}")
            if relative not in files:
                files.append(relative)
    return files


def extract_robosuite_models(wheel: Path, destination: Path, expected_sha256: str = ROBOSUITE_WHEEL_SHA256) -> None:
    """Check ``wheel``'s SHA-256 and copy the arms' MJCF files, their meshes and the license into ``destination``.

    Writes ``destination/<arm>/robot.xml`` for each arm, the asset files it references
    (:func:`asset_files`) beside it, and ``destination/LICENSE``.
    """
    wheel = Path(wheel)
    if not wheel.is_file():
        raise ModelUnavailableError(f"robosuite wheel not found at {wheel}")
    actual = _sha256(wheel)
    if actual != expected_sha256:
        raise ModelUnavailableError(
            f"{wheel} has SHA-256 {actual}, expected {expected_sha256} (robosuite {ROBOSUITE_VERSION})"
        )
    try:
        with zipfile.ZipFile(wheel) as archive:
            members = {"LICENSE": _LICENSE_MEMBER}
            for arm, member in ROBOSUITE_MEMBERS.items():
                members[f"{arm}/robot.xml"] = member
                model_xml = archive.read(member).decode("utf-8")
                for relative in asset_files(model_xml):
                    members[f"{arm}/{relative}"] = posixpath.join(posixpath.dirname(member), relative)
            # Assets first, the robot.xml files last: a robot.xml in the cache means its assets are there too.
            for relative, member in sorted(members.items(), key=lambda entry: entry[0].endswith("robot.xml")):
                target = destination / relative
                target.parent.mkdir(parents=True, exist_ok=True)
                partial = target.with_name(target.name + ".partial")
                partial.write_bytes(archive.read(member))
                os.replace(partial, target)
    except (zipfile.BadZipFile, KeyError, UnicodeDecodeError) as exc:
        raise ModelUnavailableError(f"{wheel} is not a robosuite {ROBOSUITE_VERSION} wheel: {exc}") from exc


def _download_wheel(folder: Path) -> Path:
    target = folder / ROBOSUITE_WHEEL_NAME
    _log.info("downloading %s (about 157 MB, once) for its robot models", ROBOSUITE_WHEEL_URL)
    try:
        with urllib.request.urlopen(ROBOSUITE_WHEEL_URL, timeout=60) as response, target.open("wb") as stream:
            shutil.copyfileobj(response, stream, 1 << 20)
    except OSError as exc:
        raise ModelUnavailableError(
            f"could not download {ROBOSUITE_WHEEL_URL} ({exc}); download it by other means, e.g. "
            f"'pip download robosuite=={ROBOSUITE_VERSION} --no-deps', and set ${WHEEL_ENV_VAR} to the file"
        ) from exc
    return target


def _obtain_models(folder: Path) -> None:
    local_wheel = os.environ.get(WHEEL_ENV_VAR)
    if local_wheel:
        extract_robosuite_models(Path(local_wheel), folder)
    else:
        with tempfile.TemporaryDirectory(dir=folder) as scratch:
            extract_robosuite_models(_download_wheel(Path(scratch)), folder)


def robosuite_model_file(arm: str) -> Path:
    """Path of ``arm``'s robosuite MJCF in the cache, obtaining the wheel first if needed."""
    folder = cache_dir("models", f"robosuite-{ROBOSUITE_VERSION}")
    target = folder / arm_spec(arm).name / "robot.xml"
    if not target.is_file():
        _obtain_models(folder)
    return target


def robosuite_visual_model_file(arm: str) -> Path:
    """Path of ``arm``'s robosuite MJCF in the cache with every mesh file it references beside it.

    Obtains the wheel (again) when the cache lacks a mesh, as a cache made before the
    meshes were kept does.
    """
    target = robosuite_model_file(arm)
    if not all((target.parent / relative).is_file() for relative in asset_files(target.read_text())):
        _obtain_models(target.parent.parent)
    return target


def _kinematic_spec(spec: mujoco.MjSpec, arm: ArmSpec) -> mujoco.MjSpec:
    """Strip ``spec`` down to its kinematic tree and add the spoon site on the last link."""
    for element in [*spec.geoms, *spec.meshes, *spec.materials, *spec.textures, *spec.actuators]:
        spec.delete(element)
    spec.compiler.fusestatic = False
    last_link = spec.body(arm.last_link)
    if last_link is None:
        raise ValueError(f"the model has no body {arm.last_link!r}")
    last_link.add_site(name=SPOON_SITE, pos=arm.spoon_offset, quat=arm.tool_quaternion)
    return spec


def compile_arm_model(arm: ArmSpec, source: str | Path | None = None) -> mujoco.MjModel:
    """Compile ``arm``'s kinematic model with the spoon site; the arm's root link is the model's world frame.

    Args:
        arm: the arm.
        source: ``None`` for the robosuite MJCF (obtained and cached as described above), or the
            path of a URDF or MJCF file of the same arm.
    """
    path = robosuite_model_file(arm.name) if source is None else Path(source)
    try:
        if path.suffix.lower() == ".urdf":
            spec = mujoco.MjSpec.from_file(str(path))
        else:
            # Parsing from a string does not look for the mesh files, which are not kept.
            spec = mujoco.MjSpec.from_string(path.read_text())
        return _kinematic_spec(spec, arm).compile()
    except (OSError, ValueError) as exc:
        raise ModelUnavailableError(f"could not compile the {arm.name} model from {path}: {exc}") from exc
