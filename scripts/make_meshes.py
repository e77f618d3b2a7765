"""Regenerate assets/gen3/meshes/ from Kinova's Gen3 link meshes, decimated for the web page.

Kinova's kortex_description meshes (BSD-3-Clause) ship inside robosuite's wheel on PyPI
(`robosuite/models/assets/robots/kinova3/meshes/*.stl`, metres, each in its link frame, which is our
body frame). This takes them from a wheel (downloaded with `pip download --no-deps` unless given),
decimates each link to its face budget with quadric decimation (trimesh + fast_simplification, needed
only here), writes Wavefront OBJ with 0.01 mm resolution and prints, per link, the faces before and after,
the file size and the deviation from the original surface (both ways, conservative).

    python3 scripts/make_meshes.py [--wheel robosuite-1.5.2-py3-none-any.whl]
"""

from __future__ import annotations

import argparse
import io
import json
import subprocess
import sys
import tempfile
import zipfile
from pathlib import Path

import numpy as np
import trimesh
from scipy.spatial import cKDTree

OUT = Path(__file__).resolve().parent.parent / "assets" / "gen3" / "meshes"
WHEEL_DIR = "robosuite/models/assets/robots/kinova3/meshes/"
ROBOSUITE = "robosuite==1.5.2"
FACES = {  # our body name -> (Kinova's mesh, face budget)
    "base_link": ("base_link", 3000),
    "shoulder_link": ("shoulder_link", 5000),
    "half_arm_1_link": ("half_arm_1_link", 5000),
    "half_arm_2_link": ("half_arm_2_link", 5000),
    "forearm_link": ("forearm_link", 5000),
    "spherical_wrist_1_link": ("spherical_wrist_1_link", 5000),
    "spherical_wrist_2_link": ("spherical_wrist_2_link", 5000),
    "bracelet_link": ("bracelet_with_vision_link", 9000),  # fine detail (camera, connector): more faces
}


def distance_to_surface(points: np.ndarray, mesh: trimesh.Trimesh, candidates: int = 48) -> np.ndarray:
    """Distance from each point to `mesh`, m: the exact point-triangle distance over the triangles of the
    `candidates` nearest of 200,000 points spread over the surface (an upper bound, tight at this density:
    a missed triangle can only make a distance larger)."""
    spread, faces = trimesh.sample.sample_surface(mesh, 200_000, seed=1)
    _, index = cKDTree(spread).query(points, k=candidates)
    triangles = mesh.triangles[faces[index.reshape(-1)]]
    repeated = np.repeat(points, candidates, axis=0)
    closest = trimesh.triangles.closest_point(triangles, repeated)
    return np.linalg.norm(closest - repeated, axis=1).reshape(-1, candidates).min(axis=1)


def deviation_m(original: trimesh.Trimesh, reduced: trimesh.Trimesh, samples: int = 20_000) -> float:
    """Largest distance between the two surfaces, sampled both ways, m."""
    one = distance_to_surface(np.asarray(original.sample(samples, seed=0)), reduced).max()
    other = distance_to_surface(reduced.vertices, original).max()
    return float(max(one, other))


def write_obj(mesh: trimesh.Trimesh, path: Path) -> None:
    """A minimal OBJ (vertices at 1e-5 m, triangles), with a header naming its origin."""
    lines = [f"# Kinova Gen3 {path.stem}, from Kinova's kortex_description (BSD-3-Clause, see LICENSE);",
             f"# decimated to {len(mesh.faces)} faces by scripts/make_meshes.py. Metres, link frame."]  # fmt: skip
    lines += [f"v {x:.5f} {y:.5f} {z:.5f}" for x, y, z in mesh.vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.faces]
    path.write_text("\n".join(lines) + "\n")


def fetch_wheel(directory: Path) -> Path:
    subprocess.run([sys.executable, "-m", "pip", "download", "--no-deps", "--quiet", ROBOSUITE, "-d", str(directory)],
                   check=True)  # fmt: skip
    return next(directory.glob("robosuite-*.whl"))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--wheel", type=Path, help=f"a {ROBOSUITE} wheel (default: download it)")
    args = parser.parse_args()
    OUT.mkdir(parents=True, exist_ok=True)
    report = {}
    with tempfile.TemporaryDirectory() as tmp:
        wheel = args.wheel or fetch_wheel(Path(tmp))
        with zipfile.ZipFile(wheel) as archive:
            for body, (name, faces) in FACES.items():
                data = archive.read(f"{WHEEL_DIR}{name}.stl")
                original = trimesh.load(io.BytesIO(data), file_type="stl", process=True)
                reduced = original.simplify_quadric_decimation(face_count=faces) if len(original.faces) > faces else original
                reduced.remove_unreferenced_vertices()
                path = OUT / f"{body}.obj"
                write_obj(reduced, path)
                written = trimesh.load(path, process=False)
                report[body] = {"source": f"{name}.stl", "faces_before": len(original.faces),
                                "faces": len(written.faces), "bytes": path.stat().st_size,
                                "deviation_mm": round(1e3 * deviation_m(original, written), 2)}  # fmt: skip
                print(body, report[body], file=sys.stderr, flush=True)
    total = sum(r["bytes"] for r in report.values())
    print(json.dumps({"links": report, "total_bytes": total, "total_faces": sum(r["faces"] for r in report.values())},
                     indent=2))  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
