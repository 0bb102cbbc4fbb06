"""A franky-sim server for simpact's tests: an FR3 on the floor plane (z = 0) speaking the libfranka protocol on
a loopback address, optionally with free boxes on the floor. Run with the franky-sim venv's python; imports
nothing from simpact.

    python frankysim/server.py --host 127.0.0.1 [--box NAME,x,y,z,sx,sy,sz,mass] [--bodies JSON]
        [--floor-friction MU]

``--bodies`` is a JSON list of free bodies: {"name", "shape": box|cylinder|sphere, "size_m": full extents,
"position", "quat_wxyz", "mass_kg", "friction", "priority"} (MuJoCo geom priority: the higher one's friction
wins a contact, as simpact's lab sets it).

Once clients may connect it answers the bridge's wire (``../wire.py``, loaded by path): ``hello`` -> the host and
MuJoCo's version; ``bodies`` -> {"bodies": {NAME: {"position": [...], "quat_wxyz": [...]}}}; ``close`` ends it.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import xml.etree.ElementTree as ET
from pathlib import Path

_spec = importlib.util.spec_from_file_location("simpact_bridge_wire", Path(__file__).resolve().parents[1] / "wire.py")
wire = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(wire)
_PROTOCOL_OUT = wire.protocol_stdout()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--box", action="append", default=[], help="NAME,x,y,z,sx,sy,sz,mass (full sizes, metres, kg)")
    ap.add_argument("--bodies", default="[]", help="a JSON list of free bodies (see the module docstring)")
    ap.add_argument("--floor-friction", type=float, default=None)
    args = ap.parse_args()

    import mujoco
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    boxes = []
    with MujocoSimulator() as sim:
        sim.add_robot()
        bodies = json.loads(args.bodies)
        for spec in args.box:
            name, *v = spec.split(",")
            x, y, z, sx, sy, sz, m = (float(a) for a in v)
            bodies.append({"name": name, "shape": "box", "size_m": [sx, sy, sz], "position": [x, y, z], "mass_kg": m})
        for b in bodies:
            name, (sx, sy, sz) = b["name"], b["size_m"]
            size = {"box": f"{sx / 2} {sy / 2} {sz / 2}", "cylinder": f"{sx / 2} {sz / 2}", "sphere": f"{sx / 2}"}
            body = ET.SubElement(
                sim.worldbody,
                "body",
                name=name,
                pos=" ".join(map(str, b["position"])),
                quat=" ".join(map(str, b.get("quat_wxyz", (1, 0, 0, 0)))),
            )
            ET.SubElement(body, "freejoint", name=f"{name}_free")
            ET.SubElement(
                body,
                "geom",
                type=b["shape"],
                size=size[b["shape"]],
                mass=str(b["mass_kg"]),
                friction=f"{b.get('friction', 0.5)} 0.005 0.0001",
                condim="4",
                priority=str(int(b.get("priority", 0))),
                rgba="0.9 0.2 0.2 1",
            )
            boxes.append(name)
        if args.floor_friction is not None:
            for g in sim.worldbody.findall("geom"):
                if g.get("name") == "ground":
                    g.set("friction", f"{args.floor_friction} 0.005 0.0001")
        with SimulationServer(sim, hostname_candidates=[args.host]) as server:
            server.run_async()

            def bodies(_req: dict) -> dict:
                out = {}
                for name in boxes:
                    bid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, name)
                    out[name] = {"position": sim.data.xpos[bid].tolist(), "quat_wxyz": sim.data.xquat[bid].tolist()}
                return {"bodies": out}

            wire.serve(
                {
                    "hello": lambda _req: {
                        "protocol": wire.PROTOCOL_VERSION,
                        "host": args.host,
                        "mujoco": mujoco.__version__,
                    },
                    "bodies": bodies,
                    "close": lambda _req: {},
                },
                _PROTOCOL_OUT,
            )
            server.running = False


if __name__ == "__main__":
    main()
