"""What crosses the boundary between Python and the compiled flight side (quadplan/flight/_fastctl.c), by name.

Three records, each defined once here as a ctypes structure with named fields:

    StepperParams   the controller bound to one MjData: the addresses it reads and writes, its loop
                    periods, the vehicle it believes in, the mixer and the gains (control.Controller)
    SegmentConfig   the physics segment between planner ticks: addresses, periods, the scenario's
                    goal, altitude and arena, the gust's constants (sim._CSegment)
    TelemetryRow    one telemetry sample, the columns sim.TELEMETRY names; the movers' (x, y, z) follow it

Python fills a structure by field name (`pack`) and hands its bytes to C; C reads the fields of the
struct of the same name in quadplan/flight/_segment_layout.h, which is generated from these definitions:

    python -m quadplan.flight.segment_layout        # rewrites quadplan/flight/_segment_layout.h

(tests/test_fastctl.py checks that the checked-in header is what this gives). The compiled module
exports the header's digest of the layout and, measured by the C compiler, each structure's size and
field offsets: quadplan.flight.control refuses at import a build whose layout is not `layout()` (a stale
build, or a compiler that lays the fields out otherwise), and C checks each structure's size when it
is handed one.
"""

from __future__ import annotations

import ctypes
import hashlib
from pathlib import Path

import numpy as np

HEADER = Path(__file__).with_name("_segment_layout.h")
_I, _D = ctypes.c_int64, ctypes.c_double


def _structure(name: str, doc: str, fields: list[tuple[str, type, str]]) -> type[ctypes.Structure]:
    """A ctypes structure from (name, type, comment) triples; the comments go into the C header."""
    return type(name, (ctypes.Structure,), {"__doc__": doc, "_fields_": [(n, t) for n, t, _ in fields],
                                            "comments": {n: c for n, _, c in fields}})


StepperParams = _structure("StepperParams", "The controller bound to one MjData (control.Controller.stepper).", [
    ("qpos_adr", _I, "qpos address of the quad's position"),
    ("qvel_adr", _I, "qvel address of its linear velocity"),
    ("quat_adr", _I, "sensordata address of the body quaternion (w, x, y, z)"),
    ("gyro_adr", _I, "sensordata address of the gyro's body rates"),
    ("ctrl_adr", _I, "ctrl address of the first of the four rotors"),
    ("outer_every", _I, "physics steps per outer (position / velocity) update"),
    ("inner_every", _I, "physics steps per inner (attitude / rate) update"),
    ("dt_outer", _D, "s"),
    ("dt_inner", _D, "s"),
    ("mass", _D, "kg, the controller's belief"),
    ("inertia", _D * 3, "kg m^2, body principal inertia"),
    ("f_lo", _D, "N, a rotor's thrust range"),
    ("f_hi", _D, "N"),
    ("ainv", _D * 16, "inverse allocation matrix, row-major: rotor thrusts from (T, tau_x, tau_y, tau_z)"),
    ("kp_xy", _D, "Gains: position -> velocity"),
    ("kp_z", _D, ""),
    ("kv_xy", _D, "Gains: velocity -> acceleration (PI)"),
    ("ki_xy", _D, ""),
    ("kv_z", _D, ""),
    ("ki_z", _D, ""),
    ("v_max_xy", _D, "m/s"),
    ("v_max_z", _D, "m/s"),
    ("tan_tilt", _D, "tan(tilt_max - tilt_margin)"),
    ("kq2_rp", _D, "2 kq_rp: attitude error (the quaternion's vector part, sin(angle / 2)) -> rate"),
    ("kq2_yaw", _D, "2 kq_yaw"),
    ("rate_max_rp", _D, "rad/s"),
    ("rate_max_yaw", _D, "rad/s"),
    ("kw_rp", _D, "Gains: body-rate PI"),
    ("ki_w_rp", _D, ""),
    ("kw_yaw", _D, ""),
    ("ki_w_yaw", _D, ""),
    ("i_limit", _D, "bound of the integrals"),
    ("i_limit_xy", _D, "bound of the horizontal velocity integrals (the wind hold)"),
    ("hover_thrust", _D, "N, the collective before the first outer update"),
])

SegmentConfig = _structure("SegmentConfig", "The physics segment between planner ticks (sim._CSegment).", [
    ("qpos_adr", _I, "qpos address of the quad's free joint (position, quaternion)"),
    ("qvel_adr", _I, "qvel address of its linear velocity"),
    ("quat_adr", _I, "sensordata address of the body quaternion"),
    ("act_adr", _I, "act address of the first of the four rotors"),
    ("quad_body", _I, "body id of the airframe (where the gust pushes)"),
    ("quad_geom", _I, "geom id of its collision geom (clearances)"),
    ("n_movers", _I, "moving obstacles: the mocap bodies 0 .. n_movers - 1"),
    ("n_steps", _I, "physics steps of the time limit"),
    ("tick_every", _I, "physics steps per planner tick"),
    ("outer_every", _I, "physics steps per gust update (the controller's outer rate)"),
    ("tele_every", _I, "physics steps per telemetry sample"),
    ("stop_on_collision", _I, "1: the first contact ends the episode"),
    ("dt", _D, "s, physics step"),
    ("goal", _D * 3, "m, (x, y, z)"),
    ("goal_3d", _I, "1: the goal is reached in 3-D (else horizontally; goal[2] unused)"),
    ("goal_tolerance", _D, "m"),
    ("altitude", _D, "m, the cruise altitude"),
    ("takeoff_tolerance", _D, "m: cruise starts within this of the altitude"),
    ("near_distance", _D, "m: obstacles nearer get their clearance every step"),
    ("gust_decay", _D, "the gust's Ornstein-Uhlenbeck decay per outer update"),
    ("gust_kick", _D, "N, its kick per standard normal"),
    ("arena", _D * 2, "m, (x, y) size"),
    ("arena_top", _D, "m: above this by 1 m the flight has diverged (inf: no top)"),
])

TelemetryRow = _structure("TelemetryRow", "One telemetry sample; n_movers (x, y, z) triples follow it.", [
    ("t", _D, "s, sim time"),
    ("pos", _D * 3, "m, world position"),
    ("quat", _D * 4, "body quaternion (w, x, y, z)"),
    ("vel", _D * 3, "m/s, world linear velocity"),
    ("vel_sp", _D * 3, "m/s, the controller's velocity setpoint"),
    ("att_sp", _D * 4, "its attitude setpoint (w, x, y, z)"),
    ("thrust", _D * 4, "N, the rotors' thrusts (actuator activations)"),
])

STRUCTURES = (StepperParams, SegmentConfig, TelemetryRow)
TELEMETRY = (*(name for name, _ in TelemetryRow._fields_), "movers")   # the telemetry's columns, in order


def pack(structure: type[ctypes.Structure], **values) -> ctypes.Structure:
    """`structure` with every field given by name (a missing or unknown name is an error, never a zero)."""
    names = [n for n, _ in structure._fields_]
    if set(values) != set(names):
        missing, unknown = sorted(set(names) - set(values)), sorted(set(values) - set(names))
        raise TypeError(f"{structure.__name__}: missing {missing}, unknown {unknown}")
    return structure(**{n: tuple(v) if isinstance(v, (list, tuple)) else v for n, v in values.items()})


def layout() -> dict[str, tuple[int, dict[str, int]]]:
    """Each structure's size and field offsets, as ctypes lays them out (compared with the compiled ones)."""
    return {st.__name__: (ctypes.sizeof(st), {n: getattr(st, n).offset for n, _ in st._fields_})
            for st in STRUCTURES}


def telemetry_dtype(n_movers: int) -> np.dtype:
    """A telemetry sample as C writes it: TelemetryRow, then the movers' (x, y, z)."""
    row = np.dtype(TelemetryRow)
    return np.dtype([(n, row.fields[n][0]) for n in row.names] + [("movers", np.float64, (n_movers, 3))])


# ------------------------------------------------------------------------------------ the C header

_C_TYPES = {_I: "int64_t", _D: "double"}


def _declaration(structure: type[ctypes.Structure]) -> str:
    lines = [f"/* {structure.__doc__} */", "typedef struct {"]
    for name, ctype in structure._fields_:
        base, size = (ctype._type_, f"[{ctype._length_}]") if issubclass(ctype, ctypes.Array) else (ctype, "")
        comment = structure.comments[name]
        lines.append(f"    {_C_TYPES[base]} {name}{size};" + (f"  /* {comment} */" if comment else ""))
    lines.append(f"}} qp_{_snake(structure.__name__)};")
    return "\n".join(lines)


def _snake(name: str) -> str:
    return "".join(f"_{c.lower()}" if c.isupper() and i else c.lower() for i, c in enumerate(name))


def _fields_macro() -> str:
    """QP_LAYOUT(STRUCT, FIELD): every structure and field, for C to report sizeof and offsetof."""
    lines = ["/* Every structure and its fields: the module reports their sizeof and offsetof (LAYOUT). */",
             "#define QP_LAYOUT(STRUCT, FIELD) \\"]
    for st in STRUCTURES:
        c_name = f"qp_{_snake(st.__name__)}"
        lines.append(f"    STRUCT({st.__name__}, {c_name}) \\")
        lines += [f"    FIELD({c_name}, {n}) \\" for n, _ in st._fields_]
    lines[-1] = lines[-1].removesuffix(" \\")
    return "\n".join(lines)


_BODY = "\n\n".join(_declaration(s) for s in STRUCTURES)
DIGEST = hashlib.sha256(_BODY.encode()).hexdigest()[:16]   # of the declarations: names, types, order


def header() -> str:
    """The text of quadplan/flight/_segment_layout.h."""
    return ("/* Generated from quadplan/flight/segment_layout.py by `python -m quadplan.flight.segment_layout`: "
            "do not edit. */\n"
            f"#ifndef QUADPLAN_SEGMENT_LAYOUT_H\n#define QUADPLAN_SEGMENT_LAYOUT_H\n#include <stdint.h>\n\n"
            f'#define QP_LAYOUT_DIGEST "{DIGEST}"\n\n{_BODY}\n\n{_fields_macro()}\n\n#endif\n')


if __name__ == "__main__":
    HEADER.write_text(header())
    print(f"wrote {HEADER}")
