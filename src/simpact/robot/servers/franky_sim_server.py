"""A franky-sim server for simpact's tests: an FR3 on the floor plane (z = 0) speaking the libfranka protocol on
a loopback address, optionally with free boxes on the floor. Run with the franky-sim venv's python; imports
nothing from simpact.

    python franky_sim_server.py --host 127.0.0.1 [--box NAME,x,y,z,sx,sy,sz,mass] ...

Prints one JSON line {"ready": true, "host": ...} once clients may connect, then answers JSON lines on stdin:
{"cmd": "bodies"} -> {"bodies": {NAME: {"position": [...], "quat_wxyz": [...]}}}; {"cmd": "quit"} ends it.
"""

from __future__ import annotations

import argparse
import json
import sys
import xml.etree.ElementTree as ET


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--host", default="127.0.0.1")
    ap.add_argument("--box", action="append", default=[], help="NAME,x,y,z,sx,sy,sz,mass (full sizes, metres, kg)")
    args = ap.parse_args()

    import mujoco
    from franky_sim import SimulationServer
    from franky_sim.mujoco_simulator import MujocoSimulator

    boxes = []
    with MujocoSimulator() as sim:
        sim.add_robot()
        for spec in args.box:
            name, *v = spec.split(",")
            x, y, z, sx, sy, sz, m = (float(a) for a in v)
            body = ET.SubElement(sim.worldbody, "body", name=name, pos=f"{x} {y} {z}")
            ET.SubElement(body, "freejoint", name=f"{name}_free")
            ET.SubElement(body, "geom", type="box", size=f"{sx / 2} {sy / 2} {sz / 2}", mass=str(m),
                          friction="0.5 0.005 0.0001", rgba="0.9 0.2 0.2 1")
            boxes.append(name)
        with SimulationServer(sim, hostname_candidates=[args.host]) as server:
            server.run_async()
            print(json.dumps({"ready": True, "host": args.host, "mujoco": mujoco.__version__}), flush=True)
            for line in sys.stdin:
                msg = json.loads(line)
                if msg.get("cmd") == "bodies":
                    out = {}
                    for name in boxes:
                        bid = mujoco.mj_name2id(sim.model, mujoco.mjtObj.mjOBJ_BODY, name)
                        out[name] = {"position": sim.data.xpos[bid].tolist(), "quat_wxyz": sim.data.xquat[bid].tolist()}
                    print(json.dumps({"bodies": out}), flush=True)
                elif msg.get("cmd") == "quit":
                    break
            server.running = False


if __name__ == "__main__":
    main()
