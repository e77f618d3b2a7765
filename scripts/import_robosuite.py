"""Make a robot folder (assets/NAME/: MJCF, meshes, licence, robot.toml) from one of robosuite's arms.

robosuite's wheel on PyPI (`robosuite==1.5.2`, MIT; its robots' meshes under their makers' licences) ships
each arm as `robosuite/models/assets/robots/NAME/robot.xml` with link meshes. This writes the arm the way
the code reads a robot (app/world/robots.py):

- `NAME.xml`: robosuite's kinematics and inertials unchanged; joint damping, friction and armature removed
  (so the plant is exactly the controller's model, as for the Gen3); one `<motor>` a joint, gear 1, its
  `forcerange` from `--motor-limits` (or robosuite's `ctrlrange`), stored but not enforced; a `tool` site at
  the end-effector body; the collision meshes as the visual geoms (group 2), decimated to `--faces` each
  (0 keeps them; decimation needs trimesh's quadric decimation, `pip install fast_simplification`).
- `robot.toml`: q₀ and the recovery posture from `--q0` (default robosuite's `init_qpos`), and the three
  scenarios in the paper's spirit, from the arm's own geometry: `paper` an unreachable goal 1.6 reaches out
  along the tool's horizontal direction at q₀ (it drives the arm into its outstretched singularity),
  `reachable` 0.15 m from the tool at q₀, `overhead` straight above the shoulder at full reach. `largest_mu`
  is the largest μ over 20,000 random postures. Edit it by hand afterwards if the arm deserves better.

    python3 scripts/import_robosuite.py panda --out assets/panda --motor-limits 87 87 87 87 12 12 12 --faces 3000
"""

from __future__ import annotations

import argparse
import io
import subprocess
import sys
import tempfile
import xml.etree.ElementTree as ET
import zipfile
from pathlib import Path

import mujoco
import numpy as np

ROBOSUITE = "robosuite==1.5.2"
EEF_BODY = "right_hand"  # robosuite's end-effector body on every single-arm robot
RGBA = "0.82 0.84 0.86 1"


def fetch_wheel(directory: Path) -> Path:
    """robosuite's wheel, downloaded from PyPI into `directory` (or found there)."""
    found = sorted(directory.glob("robosuite-1.5.2-*.whl"))
    if found:
        return found[0]
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--quiet", ROBOSUITE, "-d", str(directory)],
                   check=True)  # fmt: skip
    return next(directory.glob("robosuite-1.5.2-*.whl"))


def init_qpos(archive: zipfile.ZipFile, name: str) -> np.ndarray | None:
    """robosuite's `init_qpos` for the arm (its manipulator class returns a numpy literal), or None."""
    try:
        source = archive.read(f"robosuite/models/robots/manipulators/{name}_robot.py").decode()
    except KeyError:
        return None
    body = source.split("def init_qpos(self):", 1)[1].split("return", 1)[1].split("\n", 1)[0]
    return np.array(eval(body.strip(), {"np": np}), dtype=float)  # a literal of numpy calls from the wheel's source


def decimated_obj(data: bytes, faces: int, header: str) -> tuple[str, int, int]:
    """An STL as OBJ text (vertices at 1e-5 m), decimated to `faces` (0: as is); the text, faces before, after."""
    import trimesh

    mesh = trimesh.load(io.BytesIO(data), file_type="stl", process=True)
    before = len(mesh.faces)
    if faces and before > faces:
        mesh = mesh.simplify_quadric_decimation(face_count=faces)
        mesh.remove_unreferenced_vertices()
    lines = [f"# {header}; {len(mesh.faces)} faces (scripts/import_robosuite.py). Metres, link frame."]
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    return "\n".join(lines) + "\n", before, len(mesh.faces)


def convert(robot_xml: bytes, name: str, limits: list[float] | None) -> tuple[ET.Element, dict[str, str], list[str]]:
    """Our MJCF from robosuite's: the tree, {mesh name: its STL in the wheel's robot folder} and the joints."""
    root = ET.fromstring(robot_xml)
    root.set("model", name)
    meshes = {m.get("name"): m.get("file") for m in root.iter("mesh")}
    for section in ("asset", "actuator", "sensor", "contact", "tendon", "equality"):
        for element in root.findall(section):
            root.remove(element)
    world = root.find("worldbody")
    used: dict[str, str] = {}
    joints: list[str] = []
    for body in world.iter("body"):
        for child in list(body):
            if child.tag in ("camera", "site", "light"):
                body.remove(child)
            elif child.tag == "geom":
                mesh = child.get("mesh")
                collision = child.get("group", "0") == "0" and mesh is not None and meshes.get(mesh, "").endswith(".stl")
                body.remove(child)
                if collision:
                    used[mesh] = meshes[mesh]
                    body.append(ET.Element("geom", {"type": "mesh", "mesh": mesh, "group": "2", "contype": "0",
                                                    "conaffinity": "0", "rgba": RGBA}))  # fmt: skip
            elif child.tag == "joint":
                for attribute in ("damping", "frictionloss", "armature"):
                    child.attrib.pop(attribute, None)
                joints.append(child.get("name"))
        if body.get("name") == EEF_BODY:
            body.append(ET.Element("site", {"name": "tool", "pos": "0 0 0", "size": "0.01", "rgba": "1 0.5 0 1"}))
    asset = ET.Element("asset")
    for mesh in used:
        asset.append(ET.Element("mesh", {"name": mesh, "file": f"meshes/{mesh}.obj"}))
    root.insert(1, asset)
    actuator = ET.SubElement(root, "actuator")
    original = ET.fromstring(robot_xml).find("actuator")
    ranges = {m.get("joint"): m.get("ctrlrange") for m in original.iter("motor")} if original is not None else {}
    for i, joint in enumerate(joints):
        limit = limits[i] if limits else abs(float((ranges.get(joint) or "inf inf").split()[1]))
        ET.SubElement(actuator, "motor", {"name": joint, "joint": joint, "gear": "1", "forcelimited": "false",
                                          "forcerange": f"{-limit:g} {limit:g}"})  # fmt: skip
    return root, used, joints


def geometry(xml_path: Path, q0: np.ndarray, samples: int = 20_000) -> dict:
    """From the written MJCF: the tool pose at q₀, the shoulder (joint 2's anchor), the reach (largest
    shoulder-to-tool distance) and the largest μ, over random postures within the joints' ranges."""
    model = mujoco.MjModel.from_xml_path(str(xml_path))
    data = mujoco.MjData(model)
    site = model.site("tool").id
    rng = np.random.default_rng(0)
    low, high = model.jnt_range[:, 0], model.jnt_range[:, 1]
    jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    reach, largest_mu = 0.0, 0.0
    for k in range(samples + 1):
        data.qpos[:] = q0 if k == 0 else rng.uniform(low, high)
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        shoulder = data.xanchor[1].copy()
        if k == 0:
            tool_p, tool_R = data.site_xpos[site].copy(), data.site_xmat[site].reshape(3, 3).copy()
            q0_shoulder = shoulder
        reach = max(reach, float(np.linalg.norm(data.site_xpos[site] - shoulder)))
        mujoco.mj_jacSite(model, data, jacp, jacr, site)
        J = np.vstack([jacp, jacr])
        largest_mu = max(largest_mu, float(np.sqrt(max(np.linalg.det(J @ J.T), 0.0))))
    return {"tool_p": tool_p, "tool_R": tool_R, "shoulder": q0_shoulder, "reach": reach, "largest_mu": largest_mu}


def rpy(R: np.ndarray) -> list[float]:
    """Roll-pitch-yaw (x-y-z fixed axes) of a rotation matrix, rad."""
    pitch = float(np.arcsin(-np.clip(R[2, 0], -1.0, 1.0)))
    return [float(np.arctan2(R[2, 1], R[2, 2])), pitch, float(np.arctan2(R[1, 0], R[0, 0]))]


def robot_toml(name: str, title: str, q0: np.ndarray, g: dict, payload: float) -> str:
    """robot.toml for the arm, with the scenarios made from its geometry (see the module docstring)."""
    out = np.array([g["tool_p"][0] - g["shoulder"][0], g["tool_p"][1] - g["shoulder"][1], 0.0])
    out = out / np.linalg.norm(out) if np.linalg.norm(out) > 1e-6 else np.array([1.0, 0.0, 0.0])
    paper = g["shoulder"] + 1.6 * g["reach"] * out
    reachable = g["tool_p"] + np.array([0.0, 0.0, 0.15])
    overhead = g["shoulder"] + np.array([0.0, 0.0, g["reach"]])
    orientation = rpy(g["tool_R"])

    def vec(v) -> str:  # noqa: ANN001
        return "[" + ", ".join(repr(float(x)) for x in v) + "]"

    return f'''# {title}, from robosuite 1.5.2's `{name}` (scripts/import_robosuite.py): what the code needs beyond the MJCF.
title = "{title}"
mjcf = "{name}.xml"
tool_site = "tool"
q0 = {vec(q0)}
recovery_posture = {vec(q0)}
max_payload_kg = {payload:g}
largest_mu = {g["largest_mu"]:.4g}         # over 20,000 random postures (the ε slider's hint)

[scenarios.paper]
description = "An unreachable goal {1.6 * g['reach']:.2f} m from the shoulder ({g['reach']:.2f} m reach): into the outstretched singularity."
goal_position = {vec(paper)}
goal_rpy = {vec(orientation)}

[scenarios.reachable]
description = "A reachable goal 15 cm above the tool's start."
goal_position = {vec(reachable)}
goal_rpy = {vec(orientation)}

[scenarios.overhead]
description = "A goal straight above the shoulder at full reach: the arm stretched upright."
goal_position = {vec(overhead)}
goal_rpy = {vec(orientation)}
'''


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("name", help="robosuite's robot folder name (panda, iiwa, xarm7, ...)")
    parser.add_argument("--out", type=Path, required=True, help="the robot folder to write (assets/NAME)")
    parser.add_argument("--wheel", type=Path, help=f"a {ROBOSUITE} wheel or a folder holding it (default: download)")
    parser.add_argument("--title", help="a human name for the page (default: NAME)")
    parser.add_argument("--motor-limits", nargs="+", type=float, metavar="N·m", help="one per joint (default: ctrlrange)")
    parser.add_argument("--q0", nargs="+", type=float, metavar="RAD", help="initial posture (default: init_qpos)")
    parser.add_argument("--payload", type=float, default=3.0, help="rated payload, kg (default 3)")
    parser.add_argument("--faces", type=int, default=0, help="face budget per mesh (default 0: as robosuite ships)")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.wheel if args.wheel and args.wheel.is_file() else fetch_wheel(args.wheel or Path(tmp))
        with zipfile.ZipFile(wheel) as archive:
            folder = f"robosuite/models/assets/robots/{args.name}/"
            try:
                xml = archive.read(folder + "robot.xml")
            except KeyError:
                raise SystemExit(f"import_robosuite: {wheel} has no {folder}robot.xml") from None
            root, used, joints = convert(xml, args.name, args.motor_limits)
            if args.motor_limits and len(args.motor_limits) != len(joints):
                raise SystemExit(f"import_robosuite: --motor-limits needs {len(joints)} values, got {len(args.motor_limits)}")
            (args.out / "meshes").mkdir(parents=True, exist_ok=True)
            header = f"robosuite 1.5.2 {args.name} {{}}"
            for mesh, file in used.items():
                text, before, after = decimated_obj(archive.read(folder + file), args.faces, header.format(file))
                (args.out / "meshes" / f"{mesh}.obj").write_text(text)
                print(f"{mesh}: {before} -> {after} faces", file=sys.stderr)
            licences = [n for n in archive.namelist() if n.startswith(folder) and "LICENSE" in n.upper()]
            notice = [f"Meshes and model: robosuite 1.5.2's `{args.name}` (https://github.com/ARISE-Initiative/robosuite),"
                      " converted by scripts/import_robosuite.py.", ""]  # fmt: skip
            for path in licences + [n for n in archive.namelist() if n.endswith("licenses/LICENSE")]:
                notice += [f"--- {path} ---", archive.read(path).decode(errors="replace"), ""]
            (args.out / "meshes" / "LICENSE").write_text("\n".join(notice))
            q0 = np.array(args.q0) if args.q0 else init_qpos(archive, args.name)
    ET.indent(root)
    xml_path = args.out / f"{args.name}.xml"
    comment = (f"<!-- {args.name}: robosuite 1.5.2's model converted by scripts/import_robosuite.py (damping, "
               "friction and armature removed; one torque motor a joint, limits stored, not enforced). -->\n")  # fmt: skip
    xml_path.write_text(comment + ET.tostring(root, encoding="unicode") + "\n")
    if q0 is None or len(q0) != len(joints):
        model = mujoco.MjModel.from_xml_path(str(xml_path))
        q0 = model.jnt_range.mean(axis=1)
    g = geometry(xml_path, q0)
    (args.out / "robot.toml").write_text(robot_toml(args.name, args.title or args.name, q0, g, args.payload))
    print(f"import_robosuite: wrote {args.out} ({len(joints)} joints, reach {g['reach']:.3f} m, largest μ "
          f"{g['largest_mu']:.4g})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
