/*
 * quadplan.flight._fastctl: the cascaded controller of quadplan/flight/control.py, compiled.
 *
 * control.py is the reference and the documentation; this file repeats its arithmetic operation for
 * operation, in the same order, so that both give the same rotor thrusts to the last bit
 * (tests/test_fastctl.py checks it). Built with -ffp-contract=off so that no multiply-add is fused.
 *
 * The second half of the file is the physics segment of quadplan/flight/sim.py, compiled (see there).
 *
 * Why it exists: the inner loop runs at the physics rate (500 Hz). In Python it costs more than the
 * MuJoCo step itself; here a step is one call with no arguments: the stepper reads the state straight
 * from MjData's qpos / qvel / sensordata arrays and writes the thrusts into ctrl.
 *
 * What Python hands over (the controller's parameters, the segment's configuration) and what it reads
 * back (telemetry samples) are the named structures of quadplan/flight/segment_layout.py, declared for C in the
 * header generated from it; the module exports the layout's digest, which Python checks at import.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stddef.h>

#include "_segment_layout.h"     /* the structures Python hands over, generated from quadplan/flight/segment_layout.py */

#define GRAVITY 9.81

typedef struct {
    PyObject_HEAD
    Py_buffer qpos, qvel, sens, ctrl;
    int have_buffers;
    qp_stepper_params p;             /* addresses, periods, vehicle, mixer, gains: quadplan/flight/segment_layout.py */
    /* state */
    long tick;
    double iv[3], iw[3], qd[4], thrust, cmd[4], vel_sp[3];
    int clipped;                     /* the tilt cone clipped the last outer demand */
    /* target */
    int has_target, position_mode, climb_mode, climb_ff, feedforward, accel_ff;
    double t_z, t_yaw, t_a, t_b, t_vz, t_ff[3], t_acc[3];
} Stepper;

/* Python's min(max(v, lo), hi) */
static inline double clamp(double v, double lo, double hi) {
    double x = v;
    if (lo > x) x = lo;
    if (hi < x) x = hi;
    return x;
}

static inline double clip(double v, double limit) {
    return v > limit ? limit : (v < -limit ? -limit : v);
}

static double fit(const double *b, const double *d, double lo, double hi) {
    double k = 1.0;
    for (int i = 0; i < 4; i++) {
        if (d[i] > 1e-12) {
            double c = (hi - b[i]) / d[i];
            if (c < k) k = c;
        } else if (d[i] < -1e-12) {
            double c = (lo - b[i]) / d[i];
            if (c < k) k = c;
        }
    }
    return (0.0 > k) ? 0.0 : k;   /* max(k, 0.0) */
}

static void attitude_from_thrust_and_yaw(const double *b3, double yaw, double *q) {
    double cx = cos(yaw), cy = sin(yaw);
    double b2[3] = {-b3[2] * cy, b3[2] * cx, b3[0] * cy - b3[1] * cx};
    double n = sqrt(b2[0] * b2[0] + b2[1] * b2[1] + b2[2] * b2[2]);
    b2[0] = b2[0] / n; b2[1] = b2[1] / n; b2[2] = b2[2] / n;
    double b1[3] = {b2[1] * b3[2] - b2[2] * b3[1], b2[2] * b3[0] - b2[0] * b3[2], b2[0] * b3[1] - b2[1] * b3[0]};
    double m00 = b1[0], m01 = b2[0], m02 = b3[0];
    double m10 = b1[1], m11 = b2[1], m12 = b3[1];
    double m20 = b1[2], m21 = b2[2], m22 = b3[2];
    double tr = m00 + m11 + m22, s;
    if (tr > 0.0) {
        s = sqrt(tr + 1.0) * 2.0;
        q[0] = 0.25 * s; q[1] = (m21 - m12) / s; q[2] = (m02 - m20) / s; q[3] = (m10 - m01) / s;
    } else if (m00 > m11 && m00 > m22) {
        s = sqrt(1.0 + m00 - m11 - m22) * 2.0;
        q[0] = (m21 - m12) / s; q[1] = 0.25 * s; q[2] = (m01 + m10) / s; q[3] = (m02 + m20) / s;
    } else if (m11 > m22) {
        s = sqrt(1.0 + m11 - m00 - m22) * 2.0;
        q[0] = (m02 - m20) / s; q[1] = (m01 + m10) / s; q[2] = 0.25 * s; q[3] = (m12 + m21) / s;
    } else {
        s = sqrt(1.0 + m22 - m00 - m11) * 2.0;
        q[0] = (m10 - m01) / s; q[1] = (m02 + m20) / s; q[2] = (m12 + m21) / s; q[3] = 0.25 * s;
    }
    if (!(q[0] >= 0.0)) { q[0] = -q[0]; q[1] = -q[1]; q[2] = -q[2]; q[3] = -q[3]; }
}

static void outer(Stepper *c, const double *pos, const double *vel, const double *quat) {
    double vx, vy;
    if (c->position_mode) {
        vx = c->p.kp_xy * (c->t_a - pos[0]);
        vy = c->p.kp_xy * (c->t_b - pos[1]);
        if (c->feedforward) { vx += c->t_ff[0]; vy += c->t_ff[1]; }   /* the trajectory's velocity */
        double n = sqrt(vx * vx + vy * vy);
        if (n > c->p.v_max_xy) {
            vx = vx * c->p.v_max_xy / n;
            vy = vy * c->p.v_max_xy / n;
        }
    } else {
        vx = c->t_a;
        vy = c->t_b;
    }
    double vz;
    if (c->climb_mode) vz = c->t_vz;                                       /* velocity mode: climb */
    else if (c->climb_ff) vz = c->p.kp_z * (c->t_z - pos[2]) + c->t_ff[2];  /* a trajectory's climb */
    else vz = c->p.kp_z * (c->t_z - pos[2]);
    vz = clamp(vz, -c->p.v_max_z, c->p.v_max_z);
    double dt = c->p.dt_outer;
    double ex = vx - vel[0], ey = vy - vel[1], ez = vz - vel[2];
    double lim = c->p.i_limit, lx, ly;
    if (c->clipped) {                /* the wind hold's anti-windup (control.py) */
        double ax0 = fabs(c->iv[0]), ay0 = fabs(c->iv[1]);
        lx = (ax0 > lim) ? ax0 : lim;                    /* max(lim, abs(iv[0])) */
        ly = (ay0 > lim) ? ay0 : lim;
    } else {
        lx = ly = c->p.i_limit_xy;
    }
    c->iv[0] = clamp(c->iv[0] + ex * dt, -lx, lx);
    c->iv[1] = clamp(c->iv[1] + ey * dt, -ly, ly);
    c->iv[2] = clamp(c->iv[2] + ez * dt, -lim, lim);
    double ax = c->p.kv_xy * ex + c->p.ki_xy * c->iv[0];
    double ay = c->p.kv_xy * ey + c->p.ki_xy * c->iv[1];
    double az = c->p.kv_z * ez + c->p.ki_z * c->iv[2];
    if (c->accel_ff) { ax += c->t_acc[0]; ay += c->t_acc[1]; az += c->t_acc[2]; }   /* the trajectory's */

    double fz = az + GRAVITY;
    if (0.2 * GRAVITY > fz) fz = 0.2 * GRAVITY;       /* max(az + G, 0.2 G) */
    double a_xy_max = fz * c->p.tan_tilt;
    double n = sqrt(ax * ax + ay * ay);
    c->clipped = n > a_xy_max;
    if (c->clipped) {
        ax = ax * a_xy_max / n;
        ay = ay * a_xy_max / n;
    }
    c->vel_sp[0] = vx; c->vel_sp[1] = vy; c->vel_sp[2] = vz;

    double fn = sqrt(ax * ax + ay * ay + fz * fz);
    double b3[3] = {ax / fn, ay / fn, fz / fn};
    double w = quat[0], x = quat[1], y = quat[2], z = quat[3];
    double bz0 = 2 * (x * z + w * y), bz1 = 2 * (y * z - w * x), bz2 = 1 - 2 * (x * x + y * y);
    double proj = fn * (b3[0] * bz0 + b3[1] * bz1 + b3[2] * bz2);
    c->thrust = c->p.mass * ((0.0 > proj) ? 0.0 : proj);   /* max(proj, 0.0) */
    attitude_from_thrust_and_yaw(b3, c->t_yaw, c->qd);
}

static void mix(Stepper *c, double thrust, double tx, double ty, double tz) {
    const double *a = c->p.ainv;
    double lo = c->p.f_lo, hi = c->p.f_hi;
    thrust = clamp(thrust, 4.0 * lo, 4.0 * hi);
    double b[4], d[4], e[4], f[4];
    for (int i = 0; i < 4; i++) b[i] = a[4 * i] * thrust;
    for (int i = 0; i < 4; i++) d[i] = a[4 * i + 1] * tx + a[4 * i + 2] * ty;
    for (int i = 0; i < 4; i++) e[i] = a[4 * i + 3] * tz;
    for (int i = 0; i < 4; i++) f[i] = b[i] + d[i] + e[i];
    if (lo <= f[0] && f[0] <= hi && lo <= f[1] && f[1] <= hi && lo <= f[2] && f[2] <= hi && lo <= f[3] && f[3] <= hi) {
        for (int i = 0; i < 4; i++) c->cmd[i] = f[i];
        return;
    }
    double k = fit(b, d, lo, hi);
    for (int i = 0; i < 4; i++) b[i] = b[i] + k * d[i];
    k = fit(b, e, lo, hi);
    for (int i = 0; i < 4; i++) c->cmd[i] = clamp(b[i] + k * e[i], lo, hi);
}

static void inner(Stepper *c, const double *quat, const double *gyro) {
    double w = quat[0], x = quat[1], y = quat[2], z = quat[3];
    double dw = c->qd[0], dx = c->qd[1], dy = c->qd[2], dz = c->qd[3];
    double ew = w * dw + x * dx + y * dy + z * dz;
    double ex = w * dx - x * dw - y * dz + z * dy;
    double ey = w * dy + x * dz - y * dw - z * dx;
    double ez = w * dz - x * dy + y * dx - z * dw;
    if (ew < 0.0) { ex = -ex; ey = -ey; ez = -ez; }
    double wx = clip(c->p.kq2_rp * ex, c->p.rate_max_rp);
    double wy = clip(c->p.kq2_rp * ey, c->p.rate_max_rp);
    double wz = clip(c->p.kq2_yaw * ez, c->p.rate_max_yaw);
    double p = gyro[0], q = gyro[1], r = gyro[2];
    double ix = c->p.inertia[0], iy = c->p.inertia[1], iz = c->p.inertia[2], dt = c->p.dt_inner;
    double e0 = wx - p, e1 = wy - q, e2 = wz - r;
    double i0 = c->iw[0] = clip(c->iw[0] + e0 * dt, c->p.i_limit);
    double i1 = c->iw[1] = clip(c->iw[1] + e1 * dt, c->p.i_limit);
    double i2 = c->iw[2] = clip(c->iw[2] + e2 * dt, c->p.i_limit);
    double tx = ix * (c->p.kw_rp * e0 + c->p.ki_w_rp * i0) + (iz - iy) * q * r;
    double ty = iy * (c->p.kw_rp * e1 + c->p.ki_w_rp * i1) + (ix - iz) * p * r;
    double tz = iz * (c->p.kw_yaw * e2 + c->p.ki_w_yaw * i2) + (iy - ix) * p * q;
    mix(c, c->thrust, tx, ty, tz);
}

/* One physics step of the controller: read the state from MjData's arrays, write the thrusts into ctrl. */
static void stepper_step(Stepper *c) {
    const double *qpos = (const double *)c->qpos.buf + c->p.qpos_adr;
    const double *qvel = (const double *)c->qvel.buf + c->p.qvel_adr;
    const double *sens = (const double *)c->sens.buf;
    double *ctrl = (double *)c->ctrl.buf + c->p.ctrl_adr;
    const double *quat = sens + c->p.quat_adr, *gyro = sens + c->p.gyro_adr;
    if (c->tick % c->p.outer_every == 0) outer(c, qpos, qvel, quat);
    if (c->tick % c->p.inner_every == 0) inner(c, quat, gyro);
    c->tick += 1;
    for (int i = 0; i < 4; i++) ctrl[i] = c->cmd[i];
}

static PyObject *Stepper_step(Stepper *c, PyObject *Py_UNUSED(ignored)) {
    if (!c->has_target) {
        PyErr_SetString(PyExc_RuntimeError, "set_target before step");
        return NULL;
    }
    stepper_step(c);
    Py_RETURN_NONE;
}

static int get_double(PyObject *o, const char *name, double *out) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int get_pair(PyObject *o, const char *name, double *a, double *b, int *present) {
    PyObject *v = PyObject_GetAttrString(o, name);
    if (v == NULL) return -1;
    *present = v != Py_None;
    int ok = 0;
    if (*present) {
        PyObject *seq = PySequence_Fast(v, "a pair of numbers");
        if (seq == NULL || PySequence_Fast_GET_SIZE(seq) != 2) {
            if (seq != NULL) { PyErr_SetString(PyExc_ValueError, "expected a pair"); Py_DECREF(seq); }
            ok = -1;
        } else {
            *a = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, 0));
            *b = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, 1));
            if (PyErr_Occurred()) ok = -1;
            Py_DECREF(seq);
        }
    }
    Py_DECREF(v);
    return ok;
}

/* set_target(target): a control.Target (z, yaw, position | velocity, vz or None) */
static PyObject *Stepper_set_target(Stepper *c, PyObject *target) {
    double z, yaw, a = 0, b = 0, vz = 0.0;
    int is_pos = 0, is_vel = 0;
    if (get_double(target, "z", &z) < 0 || get_double(target, "yaw", &yaw) < 0) return NULL;
    PyObject *climb = PyObject_GetAttrString(target, "vz");
    if (climb == NULL) return NULL;
    int climb_mode = climb != Py_None;
    if (climb_mode) vz = PyFloat_AsDouble(climb);
    Py_DECREF(climb);
    if (climb_mode && vz == -1.0 && PyErr_Occurred()) return NULL;
    if (get_pair(target, "position", &a, &b, &is_pos) < 0) return NULL;
    double fa = 0.0, fb = 0.0, acc[3] = {0.0, 0.0, 0.0};
    int has_acc = 0;
    if (is_pos) {               /* a trajectory: the position with its velocity (and acceleration) */
        if (get_pair(target, "velocity", &fa, &fb, &is_vel) < 0) return NULL;
        PyObject *av = PyObject_GetAttrString(target, "acceleration");
        if (av == NULL) return NULL;
        has_acc = av != Py_None;
        if (has_acc) {
            PyObject *seq = PySequence_Fast(av, "acceleration: three numbers");
            if (seq == NULL || PySequence_Fast_GET_SIZE(seq) != 3) {
                if (seq != NULL) { PyErr_SetString(PyExc_ValueError, "acceleration: three numbers"); Py_DECREF(seq); }
                Py_DECREF(av);
                return NULL;
            }
            for (int i = 0; i < 3; i++) acc[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
            Py_DECREF(seq);
        }
        Py_DECREF(av);
        if (PyErr_Occurred()) return NULL;
    } else if (get_pair(target, "velocity", &a, &b, &is_vel) < 0) return NULL;
    if (!is_pos && !is_vel) {
        PyErr_SetString(PyExc_ValueError, "a Target has a position or a velocity");
        return NULL;
    }
    c->t_z = z; c->t_yaw = yaw; c->t_a = a; c->t_b = b; c->t_vz = vz;
    c->position_mode = is_pos;
    c->feedforward = is_pos && is_vel;
    c->climb_mode = climb_mode && !is_pos;
    c->climb_ff = climb_mode && is_pos;
    c->t_ff[0] = fa; c->t_ff[1] = fb; c->t_ff[2] = (is_pos && climb_mode) ? vz : 0.0;
    c->accel_ff = has_acc;
    for (int i = 0; i < 3; i++) c->t_acc[i] = acc[i];
    c->has_target = 1;
    Py_RETURN_NONE;
}

static PyObject *Stepper_get_qd(Stepper *c, void *closure) {
    return Py_BuildValue("(dddd)", c->qd[0], c->qd[1], c->qd[2], c->qd[3]);
}

static PyObject *Stepper_get_vel_sp(Stepper *c, void *closure) {
    return Py_BuildValue("(ddd)", c->vel_sp[0], c->vel_sp[1], c->vel_sp[2]);
}

static int take_buffer(PyObject *o, Py_buffer *view, int writable, const char *what) {
    if (PyObject_GetBuffer(o, view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0)) < 0)
        return -1;
    if (view->itemsize != 8 || view->format == NULL || strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s: expected a contiguous float64 array", what);
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

/* A structure of quadplan/flight/segment_layout.py, handed over as its bytes, into `out` (of `size` bytes). */
static int read_struct(PyObject *o, void *out, size_t size, const char *what) {
    Py_buffer view;
    if (PyObject_GetBuffer(o, &view, PyBUF_C_CONTIGUOUS) < 0) return -1;
    int ok = view.len == (Py_ssize_t)size;
    if (ok) memcpy(out, view.buf, size);
    else PyErr_Format(PyExc_TypeError, "%s: expected %zu bytes (quadplan.flight.segment_layout), got %zd", what, size, view.len);
    PyBuffer_Release(&view);
    return ok ? 0 : -1;
}

/* Stepper(qpos, qvel, sensordata, ctrl, params): params a segment_layout.StepperParams */
static int Stepper_init(Stepper *c, PyObject *args, PyObject *kwds) {
    PyObject *qpos, *qvel, *sens, *ctrl, *params;
    if (!PyArg_ParseTuple(args, "OOOOO", &qpos, &qvel, &sens, &ctrl, &params)) return -1;
    if (read_struct(params, &c->p, sizeof c->p, "params") < 0) return -1;
    if (take_buffer(qpos, &c->qpos, 0, "qpos") < 0) return -1;
    if (take_buffer(qvel, &c->qvel, 0, "qvel") < 0) { PyBuffer_Release(&c->qpos); return -1; }
    if (take_buffer(sens, &c->sens, 0, "sensordata") < 0) {
        PyBuffer_Release(&c->qpos); PyBuffer_Release(&c->qvel); return -1;
    }
    if (take_buffer(ctrl, &c->ctrl, 1, "ctrl") < 0) {
        PyBuffer_Release(&c->qpos); PyBuffer_Release(&c->qvel); PyBuffer_Release(&c->sens); return -1;
    }
    c->have_buffers = 1;
    const qp_stepper_params *p = &c->p;
    if (p->qpos_adr < 0 || p->qpos_adr + 3 > c->qpos.len / 8 || p->qvel_adr < 0 || p->qvel_adr + 3 > c->qvel.len / 8 ||
        p->quat_adr < 0 || p->quat_adr + 4 > c->sens.len / 8 || p->gyro_adr < 0 || p->gyro_adr + 3 > c->sens.len / 8 ||
        p->ctrl_adr < 0 || p->ctrl_adr + 4 > c->ctrl.len / 8) {
        PyErr_SetString(PyExc_IndexError, "an address is outside its array");
        return -1;
    }
    c->thrust = p->hover_thrust;
    if (c->p.outer_every < 1 || c->p.inner_every < 1) {
        PyErr_SetString(PyExc_ValueError, "loop periods must be >= 1 step");
        return -1;
    }
    c->tick = 0;
    for (int i = 0; i < 3; i++) { c->iv[i] = 0.0; c->iw[i] = 0.0; c->vel_sp[i] = 0.0; }
    c->qd[0] = 1.0; c->qd[1] = c->qd[2] = c->qd[3] = 0.0;
    for (int i = 0; i < 4; i++) c->cmd[i] = 0.0;
    c->clipped = 0;
    c->has_target = 0;
    return 0;
}

static void Stepper_dealloc(Stepper *c) {
    if (c->have_buffers) {
        PyBuffer_Release(&c->qpos); PyBuffer_Release(&c->qvel);
        PyBuffer_Release(&c->sens); PyBuffer_Release(&c->ctrl);
    }
    Py_TYPE(c)->tp_free((PyObject *)c);
}

static PyMethodDef Stepper_methods[] = {
    {"step", (PyCFunction)Stepper_step, METH_NOARGS, "One physics step: read the state, write the rotor thrusts."},
    {"set_target", (PyCFunction)Stepper_set_target, METH_O, "Hold this control.Target from now on."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Stepper_getset[] = {
    {"attitude_setpoint", (getter)Stepper_get_qd, NULL, "desired attitude (w, x, y, z)", NULL},
    {"last_vel_sp", (getter)Stepper_get_vel_sp, NULL, "velocity setpoint of the last outer update", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject StepperType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "quadplan.flight._fastctl.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The compiled controller bound to one MjData (see quadplan.flight.control.Controller.stepper).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Stepper_init,
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_methods = Stepper_methods,
    .tp_getset = Stepper_getset,
};

/* ====================================================================================================
 * The physics segment: the steps between two planner ticks, in C (quadplan/flight/sim.py's _PySegment is the
 * reference and the documentation; this repeats it operation for operation, in the same order).
 *
 * Why it exists: around a 3-4 us mj_step, the Python loop spent about 10 us per step on its own
 * bookkeeping. Here a segment of steps (up to the next planner tick) runs without returning to Python:
 * movers, gust, controller, mj_step, effort, path length, clearances, contact events, divergence,
 * success / timeout checks and telemetry.
 *
 * MuJoCo is reached through function pointers that Python resolves in the very libmujoco the mujoco
 * package loaded (bind_mujoco), so the extension has no link-time dependency on it; the structs come
 * from the headers the mujoco wheel ships, and bind_mujoco refuses a library whose mj_version() differs
 * from the headers' (quadplan then flies the Python segment). Built without those headers
 * (QUADPLAN_NO_MUJOCO_HEADERS), only the controller above is compiled.
 *
 * No MuJoCo callback is installed (mjcb_control is process-global, for every model): the segment calls
 * mj_step itself between its own bookkeeping, holding the GIL throughout, and its state is its own, so
 * segments of different episodes (threads, recorders, an RL environment) cannot see each other.
 * An mju_error inside mj_step would not come back as a Python exception here (the bindings' handler
 * throws through C frames); MuJoCo raises those only for invalid models or exhausted memory.
 * ================================================================================================== */
#ifndef QUADPLAN_NO_MUJOCO_HEADERS
#include <mujoco/mujoco.h>

#define NEAR_EVERY 25          /* as quadplan/flight/sim.py */
#define DIVERGENCE_EVERY 25
#define NORMALS_BLOCK 64       /* gust normals drawn from the Generator this many rows at a time */
#define BOUND_MARGIN 0.01      /* m: a cheap lower bound this far above what a clearance could change skips
                                  mj_geomDistance (~2 us a call, the segment's largest cost after mj_step) */

static int (*p_mj_version)(void);
static void (*p_mj_step)(const mjModel *, mjData *);
static mjtNum (*p_mj_geomDistance)(const mjModel *, mjData *, int, int, mjtNum, mjtNum *);

enum { R_NONE = 0, R_TICK, R_CRUISE, R_SUCCESS, R_TIMEOUT, R_COLLISION, R_DIVERGED, R_PAUSE, R_NREASON };
static const char *REASON_NAMES[R_NREASON] = {"", "tick", "cruise", "success", "timeout", "collision", "diverged",
                                              "pause"};
static PyObject *REASONS[R_NREASON];

typedef struct {
    PyObject_HEAD
    PyObject *model_obj, *data_obj, *stepper_obj, *rng;   /* kept alive: the pointers below are theirs */
    Py_buffer track;
    int have_track;
    const mjModel *m;
    mjData *d;
    Stepper *ctl;
    /* constants */
    qp_segment_config c;             /* addresses, periods, scenario, gusts: quadplan/flight/segment_layout.py */
    int n_obstacles;
    double quad_rbound;
    double *obstacle_radius;         /* per obstacle: horizontal radius about its centre's vertical line */
    unsigned char *is_quad;          /* per geom */
    int *obstacle_of;                /* per geom: obstacle index or -1 */
    int *obstacle_geoms;             /* per obstacle */
    unsigned char *is_moving;        /* per obstacle */
    /* state */
    long step, pause_step;           /* pause_step: advance() stops once at the start of that step, or -1 */
    int cruising, pre_done;
    double x, y, z, last_x, last_y, last_z, gust[3];
    /* tallies */
    double effort, path_length, path_length_3d, min_clear[2];
    long collisions, first_step;
    int first_obstacle;
    double first_x, first_y;
    int *near, n_near, n_in_contact;
    unsigned char *in_contact, *touching;
    PyObject *detail;
    double *normals;                 /* drawn, not yet used: rows [normals_pos, normals_n) */
    long normals_pos, normals_n;
    char *tele;                      /* samples: a qp_telemetry_row, then the movers' (x, y) */
    long tele_rows, tele_cap;
    size_t tele_row_size;            /* bytes per sample */
} Segment;

/* Obstacle i's clearance into the minima, as _PySegment._clearance; but when a lower bound shows that
 * it is at least `above` + BOUND_MARGIN (so that it could change nothing the caller needs), the bound is
 * returned instead of the exact call. The bound: the horizontal distance between the geoms' centres,
 * less the quad's bounding sphere and the obstacle's horizontal radius (obstacles are vertical prisms;
 * any other geom gets its bounding sphere). Results are therefore the same as the reference's. */
static double clearance(Segment *s, int i, double above) {
    int k = s->is_moving[i] ? 1 : 0, g = s->obstacle_geoms[i];
    const double *q = s->d->geom_xpos + 3 * s->c.quad_geom, *o = s->d->geom_xpos + 3 * g;
    double dx = q[0] - o[0], dy = q[1] - o[1];
    double bound = sqrt(dx * dx + dy * dy) - s->quad_rbound - s->obstacle_radius[i];
    if (above < s->min_clear[k]) above = s->min_clear[k];
    if (bound >= above + BOUND_MARGIN) return bound;
    double c = p_mj_geomDistance(s->m, s->d, s->c.quad_geom, g, 10.0, NULL);
    if (c < s->min_clear[k]) s->min_clear[k] = c;
    return c;
}

static void update_near(Segment *s) {
    s->n_near = 0;
    for (int i = 0; i < s->n_obstacles; i++)
        if (clearance(s, i, s->c.near_distance) < s->c.near_distance) s->near[s->n_near++] = i;
}

/* The next row of three standard normals, drawn from the episode's Generator in blocks: the same
 * sequence as one standard_normal(3) per outer step (rows drawn past the episode's end are never used,
 * and nothing else draws from that Generator). */
static const double *next_normals(Segment *s) {
    if (s->normals_pos >= s->normals_n) {
        PyObject *arr = PyObject_CallMethod(s->rng, "standard_normal", "((ii))", NORMALS_BLOCK, 3);
        if (arr == NULL) return NULL;
        Py_buffer view;
        int bad = PyObject_GetBuffer(arr, &view, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0;
        if (!bad && (view.len != NORMALS_BLOCK * 3 * 8 || strcmp(view.format, "d") != 0)) {
            PyErr_SetString(PyExc_TypeError, "standard_normal gave an unexpected array");
            PyBuffer_Release(&view);
            bad = 1;
        }
        if (!bad) {
            memcpy(s->normals, view.buf, NORMALS_BLOCK * 3 * sizeof(double));
            PyBuffer_Release(&view);
        }
        Py_DECREF(arr);
        if (bad) return NULL;
        s->normals_pos = 0;
        s->normals_n = NORMALS_BLOCK;
    }
    return s->normals + 3 * s->normals_pos++;
}

static int log_sample(Segment *s) {
    if (s->tele_rows == s->tele_cap) {
        long cap = s->tele_cap ? 2 * s->tele_cap : 256;
        char *t = PyMem_Realloc(s->tele, (size_t)cap * s->tele_row_size);
        if (t == NULL) { PyErr_NoMemory(); return -1; }
        s->tele = t;
        s->tele_cap = cap;
    }
    const mjData *d = s->d;
    qp_telemetry_row *r = (qp_telemetry_row *)(s->tele + (size_t)s->tele_rows++ * s->tele_row_size);
    r->t = d->time;
    for (int i = 0; i < 3; i++) r->pos[i] = d->qpos[s->c.qpos_adr + i];
    for (int i = 0; i < 4; i++) r->quat[i] = d->sensordata[s->c.quat_adr + i];
    for (int i = 0; i < 3; i++) r->vel[i] = d->qvel[s->c.qvel_adr + i];
    for (int i = 0; i < 3; i++) r->vel_sp[i] = s->ctl->vel_sp[i];
    for (int i = 0; i < 4; i++) r->att_sp[i] = s->ctl->qd[i];
    for (int i = 0; i < 4; i++) r->thrust[i] = d->act[s->c.act_adr + i];
    double *movers = (double *)(r + 1);
    for (int i = 0; i < 3 * s->c.n_movers; i++) movers[i] = d->mocap_pos[i];
    return 0;
}

/* The pause, _success, _timeout and the cruise / tick checks at the start of a step (movers placed first). */
static int pre_step(Segment *s) {
    long st = s->step;
    if (s->c.n_movers) {
        const double *tr = (const double *)s->track.buf + (size_t)st * s->c.n_movers * 3;
        for (int i = 0; i < 3 * s->c.n_movers; i++) s->d->mocap_pos[i] = tr[i];
    }
    if (st == s->pause_step) {
        s->pause_step = -1;
        return R_PAUSE;
    }
    double dx = s->c.goal[0] - s->x, dy = s->c.goal[1] - s->y, dz = s->c.goal_3d ? s->c.goal[2] - s->z : 0.0;
    if (sqrt(dx * dx + dy * dy + dz * dz) < s->c.goal_tolerance) return R_SUCCESS;
    if (st >= s->c.n_steps) return R_TIMEOUT;
    if (!s->cruising && fabs(s->z - s->c.altitude) < s->c.takeoff_tolerance) {
        s->cruising = 1;
        return R_CRUISE;
    }
    if (s->cruising && st % s->c.tick_every == 0) {
        s->pre_done = 1;
        return R_TICK;
    }
    return R_NONE;
}

/* _PySegment._collision: a new contact event per obstacle touched anew; 1 when the episode stops. */
static int collision(Segment *s) {
    const mjData *d = s->d;
    if (d->ncon == 0 && s->n_in_contact == 0) return 0;
    memset(s->touching, 0, (size_t)s->n_obstacles);
    int ngeom = s->m->ngeom;
    for (int c = 0; c < d->ncon; c++) {
        int g1 = d->contact[c].geom[0], g2 = d->contact[c].geom[1];
        int q1 = g1 >= 0 && g1 < ngeom && s->is_quad[g1], q2 = g2 >= 0 && g2 < ngeom && s->is_quad[g2];
        int o1 = (g1 >= 0 && g1 < ngeom) ? s->obstacle_of[g1] : -1;
        int o2 = (g2 >= 0 && g2 < ngeom) ? s->obstacle_of[g2] : -1;
        if (q1 && o2 >= 0) s->touching[o2] = 1;
        else if (q2 && o1 >= 0) s->touching[o1] = 1;
    }
    s->n_in_contact = 0;
    for (int i = 0; i < s->n_obstacles; i++) {       /* in obstacle order, as sorted() in Python */
        if (s->touching[i] && !s->in_contact[i]) {
            s->collisions += 1;
            if (s->first_obstacle < 0) {
                s->first_obstacle = i;
                s->first_step = s->step;
                s->first_x = s->x;
                s->first_y = s->y;
            }
        }
        s->in_contact[i] = s->touching[i];
        s->n_in_contact += s->touching[i];
    }
    return s->first_obstacle >= 0 && s->c.stop_on_collision;
}

/* _diverged: 1 with s->detail set, 0, or -1 on a Python error. */
static int diverged(Segment *s) {
    const mjData *d = s->d;
    const double *q = d->qpos + s->c.qpos_adr;
    int finite = 1;
    for (int i = 0; i < 7; i++) finite = finite && isfinite(q[i]);
    for (int i = 0; i < s->m->nv; i++) finite = finite && isfinite(d->qvel[i]);
    PyObject *detail = NULL;
    if (!finite) {
        detail = Py_BuildValue("(s)", "non-finite");
    } else {
        int warning = -1;
        for (int i = 0; i < mjNWARNING && warning < 0; i++)
            if (d->warning[i].number > 0) warning = i;
        double x = q[4], y = q[5];
        if (warning >= 0)
            detail = Py_BuildValue("(si)", "warning", warning);
        else if (acos(clamp(1.0 - 2.0 * (x * x + y * y), -1.0, 1.0)) > M_PI / 2)
            detail = Py_BuildValue("(s)", "flipped");
        else if (!(-1.0 <= q[0] && q[0] <= s->c.arena[0] + 1.0 && -1.0 <= q[1] && q[1] <= s->c.arena[1] + 1.0 &&
                   q[2] <= s->c.arena_top + 1.0))
            detail = Py_BuildValue("(sdddO)", "arena", q[0], q[1], q[2],
                                   (-1.0 <= q[0] && q[0] <= s->c.arena[0] + 1.0 && -1.0 <= q[1] &&
                                    q[1] <= s->c.arena[1] + 1.0) ? Py_False : Py_True);
        else
            return 0;
    }
    if (detail == NULL) return -1;
    Py_XSETREF(s->detail, detail);
    return 1;
}

/* _PySegment._physics_step: gust, controller, mj_step, the tallies and the checks on the new state. */
static int physics_step(Segment *s) {
    mjData *d = s->d;
    long st = s->step;
    if (st % s->c.outer_every == 0) {      /* the gust changes at the controller's outer rate */
        const double *n = next_normals(s);
        if (n == NULL) return -1;
        for (int i = 0; i < 3; i++) s->gust[i] = s->c.gust_decay * s->gust[i] + s->c.gust_kick * n[i];
        s->gust[2] = 0.0;
        for (int i = 0; i < 3; i++) d->xfrc_applied[6 * s->c.quad_body + i] = s->gust[i];
    }
    if (st % NEAR_EVERY == 0) update_near(s);
    stepper_step(s->ctl);
    p_mj_step(s->m, d);
    s->step = st = st + 1;
    /* _tally */
    const double *a = d->act + s->c.act_adr;
    s->effort += (a[0] + a[1] + a[2] + a[3]) * s->c.dt;
    s->x = d->qpos[s->c.qpos_adr];
    s->y = d->qpos[s->c.qpos_adr + 1];
    s->z = d->qpos[s->c.qpos_adr + 2];
    double dx = s->x - s->last_x, dy = s->y - s->last_y, dz = s->z - s->last_z;
    s->path_length += sqrt(dx * dx + dy * dy);
    s->path_length_3d += sqrt(dx * dx + dy * dy + dz * dz);
    s->last_x = s->x;
    s->last_y = s->y;
    s->last_z = s->z;
    for (int k = 0; k < s->n_near; k++) clearance(s, s->near[k], -INFINITY);
    if (collision(s)) return R_COLLISION;
    if (st % s->c.tele_every == 0 && log_sample(s) < 0) return -1;
    if (st % DIVERGENCE_EVERY == 0) {
        int why = diverged(s);
        if (why) return why < 0 ? -1 : R_DIVERGED;
    }
    return R_NONE;
}

static PyObject *reason(int why) {
    if (why < 0) return NULL;
    Py_INCREF(REASONS[why]);
    return REASONS[why];
}

static PyObject *Segment_advance(Segment *s, PyObject *Py_UNUSED(ignored)) {
    if (s->m == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Segment not initialised");
        return NULL;
    }
    if (!s->ctl->has_target) {
        PyErr_SetString(PyExc_RuntimeError, "set the controller's target before advancing");
        return NULL;
    }
    int why;
    if (s->pre_done) {                /* the tick's setpoint is set: fly this step's physics */
        s->pre_done = 0;
        if ((why = physics_step(s)) != R_NONE) return reason(why);
    }
    for (;;) {
        why = pre_step(s);
        if (why == R_NONE) why = physics_step(s);
        if (why != R_NONE) return reason(why);
    }
}

static PyObject *Segment_pause_at(Segment *s, PyObject *arg) {
    long step = PyLong_AsLong(arg);
    if (step == -1 && PyErr_Occurred()) return NULL;
    s->pause_step = step;
    Py_RETURN_NONE;
}

static PyObject *Segment_log(Segment *s, PyObject *Py_UNUSED(ignored)) {
    if (log_sample(s) < 0) return NULL;
    Py_RETURN_NONE;
}

static PyObject *Segment_final_clearances(Segment *s, PyObject *Py_UNUSED(ignored)) {
    for (int i = 0; i < s->n_obstacles; i++) clearance(s, i, -INFINITY);
    Py_RETURN_NONE;
}

static PyObject *Segment_telemetry_rows(Segment *s, PyObject *Py_UNUSED(ignored)) {
    return PyBytes_FromStringAndSize((const char *)s->tele, (Py_ssize_t)(s->tele_rows * s->tele_row_size));
}

static int int_list(PyObject *seq, int n, int lo, int hi, int *out, const char *what) {
    PyObject *f = PySequence_Fast(seq, what);
    if (f == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(f) != n) {
        PyErr_Format(PyExc_ValueError, "%s: expected %d items", what, n);
        Py_DECREF(f);
        return -1;
    }
    for (int i = 0; i < n; i++) {
        long v = PyLong_AsLong(PySequence_Fast_GET_ITEM(f, i));
        if (v == -1 && PyErr_Occurred()) { Py_DECREF(f); return -1; }
        if (v < lo || v > hi) {
            PyErr_Format(PyExc_ValueError, "%s: %ld is out of range", what, v);
            Py_DECREF(f);
            return -1;
        }
        out[i] = (int)v;
    }
    Py_DECREF(f);
    return 0;
}

static void *zalloc(size_t n) {
    void *p = PyMem_Calloc(n ? n : 1, 1);
    if (p == NULL) PyErr_NoMemory();
    return p;
}

/* Segment(model, data, stepper, rng, track, quad_geoms, obstacle_geoms, is_moving, config): config a
 * segment_layout.SegmentConfig, track the movers' (x, y, z) at every step */
static int Segment_init(Segment *s, PyObject *args, PyObject *kwds) {
    PyObject *model, *data, *stepper, *rng, *track, *quad_geoms, *geoms, *moving, *config;
    if (s->m != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Segment already initialised");
        return -1;
    }
    if (p_mj_step == NULL) {
        PyErr_SetString(PyExc_RuntimeError, "MuJoCo not bound (bind_mujoco)");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "OOO!OOOOOO", &model, &data, &StepperType, &stepper, &rng, &track, &quad_geoms,
                          &geoms, &moving, &config))
        return -1;
    if (read_struct(config, &s->c, sizeof s->c, "config") < 0) return -1;
    const qp_segment_config *c = &s->c;
    PyObject *ma = PyObject_GetAttrString(model, "_address"), *da = PyObject_GetAttrString(data, "_address");
    const mjModel *m = ma ? PyLong_AsVoidPtr(ma) : NULL;
    mjData *d = da ? PyLong_AsVoidPtr(da) : NULL;
    Py_XDECREF(ma);
    Py_XDECREF(da);
    if (m == NULL || d == NULL) {
        if (!PyErr_Occurred()) PyErr_SetString(PyExc_TypeError, "expected a mujoco MjModel and MjData");
        return -1;
    }
    Stepper *ctl = (Stepper *)stepper;
    if (ctl->qpos.buf != (void *)d->qpos || ctl->ctrl.buf != (void *)d->ctrl) {
        PyErr_SetString(PyExc_ValueError, "the stepper is bound to another MjData");
        return -1;
    }
    s->n_obstacles = (int)PySequence_Size(geoms);
    if (s->n_obstacles < 0) return -1;
    if (c->qpos_adr < 0 || c->qpos_adr + 7 > m->nq || c->qvel_adr < 0 || c->qvel_adr + 3 > m->nv ||
        c->quat_adr < 0 || c->quat_adr + 4 > m->nsensordata || c->act_adr < 0 || c->act_adr + 4 > m->na ||
        c->quad_body < 0 || c->quad_body >= m->nbody || c->quad_geom < 0 || c->quad_geom >= m->ngeom ||
        c->n_movers < 0 || c->n_movers > m->nmocap || c->n_steps < 0 || c->tick_every < 1 || c->outer_every < 1 ||
        c->tele_every < 1) {
        PyErr_SetString(PyExc_ValueError, "an address or period is out of range");
        return -1;
    }
    if (PyObject_GetBuffer(track, &s->track, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    s->have_track = 1;
    if (strcmp(s->track.format, "d") != 0 || s->track.len != (c->n_steps + 1) * c->n_movers * 3 * 8) {
        PyErr_SetString(PyExc_ValueError, "track: expected (n_steps + 1, n_movers, 3) float64");
        return -1;
    }
    int ngeom = m->ngeom, nob = s->n_obstacles;
    int *quad = zalloc(sizeof(int) * (size_t)ngeom), *is_mov = zalloc(sizeof(int) * (size_t)nob);
    s->is_quad = zalloc((size_t)ngeom);
    s->obstacle_of = zalloc(sizeof(int) * (size_t)ngeom);
    s->obstacle_geoms = zalloc(sizeof(int) * (size_t)nob);
    s->is_moving = zalloc((size_t)nob);
    s->near = zalloc(sizeof(int) * (size_t)nob);
    s->in_contact = zalloc((size_t)nob);
    s->touching = zalloc((size_t)nob);
    s->obstacle_radius = zalloc(sizeof(double) * (size_t)nob);
    s->normals = zalloc(NORMALS_BLOCK * 3 * sizeof(double));
    int ok = quad && is_mov && s->is_quad && s->obstacle_of && s->obstacle_geoms && s->is_moving && s->near &&
             s->in_contact && s->touching && s->obstacle_radius && s->normals;
    Py_ssize_t nquad = ok ? PySequence_Size(quad_geoms) : -1;
    ok = ok && nquad >= 0 && nquad <= ngeom && int_list(quad_geoms, (int)nquad, 0, ngeom - 1, quad, "quad_geoms") == 0 &&
         int_list(geoms, nob, 0, ngeom - 1, s->obstacle_geoms, "obstacle_geoms") == 0 &&
         int_list(moving, nob, 0, 1, is_mov, "is_moving") == 0;
    if (ok) {
        for (int g = 0; g < ngeom; g++) s->obstacle_of[g] = -1;
        for (int k = 0; k < nquad; k++) s->is_quad[quad[k]] = 1;
        for (int i = 0; i < nob; i++) {
            int g = s->obstacle_geoms[i];
            const double *size = m->geom_size + 3 * g;
            s->obstacle_of[g] = i;
            s->is_moving[i] = (unsigned char)is_mov[i];
            /* Obstacles only ever turn about the vertical (yaw), so their footprint bounds them; a geom
             * of any other kind or pose is never skipped. */
            int upright = d->geom_xmat[9 * g + 8] == 1.0;
            if (upright && m->geom_type[g] == mjGEOM_CYLINDER) s->obstacle_radius[i] = size[0];
            else if (m->geom_type[g] == mjGEOM_SPHERE) s->obstacle_radius[i] = size[0];
            else if (upright && m->geom_type[g] == mjGEOM_BOX) s->obstacle_radius[i] = sqrt(size[0] * size[0] + size[1] * size[1]);
            else s->obstacle_radius[i] = INFINITY;
        }
    }
    PyMem_Free(quad);
    PyMem_Free(is_mov);
    if (!ok) return -1;

    s->quad_rbound = m->geom_rbound[c->quad_geom] > 0 ? m->geom_rbound[c->quad_geom] : INFINITY;
    s->x = d->qpos[c->qpos_adr]; s->y = d->qpos[c->qpos_adr + 1]; s->z = d->qpos[c->qpos_adr + 2];
    s->last_x = s->x; s->last_y = s->y; s->last_z = s->z;
    s->min_clear[0] = s->min_clear[1] = INFINITY;
    s->first_obstacle = -1;
    s->pause_step = -1;
    s->tele_row_size = sizeof(qp_telemetry_row) + 3 * (size_t)s->c.n_movers * sizeof(double);
    Py_INCREF(model); Py_INCREF(data); Py_INCREF(stepper); Py_INCREF(rng);
    s->model_obj = model; s->data_obj = data; s->stepper_obj = stepper; s->rng = rng;
    s->ctl = ctl;
    s->d = d;
    s->m = m;                         /* last: marks the segment initialised */
    return 0;
}

static void Segment_dealloc(Segment *s) {
    if (s->have_track) PyBuffer_Release(&s->track);
    PyMem_Free(s->is_quad); PyMem_Free(s->obstacle_of); PyMem_Free(s->obstacle_geoms); PyMem_Free(s->is_moving);
    PyMem_Free(s->near); PyMem_Free(s->in_contact); PyMem_Free(s->touching); PyMem_Free(s->normals);
    PyMem_Free(s->obstacle_radius);
    PyMem_Free(s->tele);
    Py_XDECREF(s->model_obj); Py_XDECREF(s->data_obj); Py_XDECREF(s->stepper_obj); Py_XDECREF(s->rng);
    Py_XDECREF(s->detail);
    Py_TYPE(s)->tp_free((PyObject *)s);
}

static PyObject *Segment_get_min_clear(Segment *s, void *closure) {
    return Py_BuildValue("(dd)", s->min_clear[0], s->min_clear[1]);
}

static PyObject *Segment_get_first_hit(Segment *s, void *closure) {
    if (s->first_obstacle < 0) Py_RETURN_NONE;
    return Py_BuildValue("(ildd)", s->first_obstacle, s->first_step, s->first_x, s->first_y);
}

static PyObject *Segment_get_detail(Segment *s, void *closure) {
    PyObject *v = s->detail ? s->detail : Py_None;
    Py_INCREF(v);
    return v;
}

static PyObject *Segment_get_step(Segment *s, void *c) { return PyLong_FromLong(s->step); }
static PyObject *Segment_get_collisions(Segment *s, void *c) { return PyLong_FromLong(s->collisions); }
static PyObject *Segment_get_cruising(Segment *s, void *c) { return PyBool_FromLong(s->cruising); }
static PyObject *Segment_get_effort(Segment *s, void *c) { return PyFloat_FromDouble(s->effort); }
static PyObject *Segment_get_path_length(Segment *s, void *c) { return PyFloat_FromDouble(s->path_length); }
static PyObject *Segment_get_path_length_3d(Segment *s, void *c) { return PyFloat_FromDouble(s->path_length_3d); }

static PyMethodDef Segment_methods[] = {
    {"advance", (PyCFunction)Segment_advance, METH_NOARGS,
     "Run physics steps to the next stop; returns tick, cruise, pause, success, timeout, collision or diverged."},
    {"pause_at", (PyCFunction)Segment_pause_at, METH_O,
     "advance() stops once with 'pause' at the start of this step (before its checks and physics); -1: never."},
    {"log", (PyCFunction)Segment_log, METH_NOARGS, "Append one telemetry sample."},
    {"final_clearances", (PyCFunction)Segment_final_clearances, METH_NOARGS,
     "Every obstacle's clearance now, into the minima."},
    {"telemetry_rows", (PyCFunction)Segment_telemetry_rows, METH_NOARGS, "The telemetry samples as bytes (segment_layout.telemetry_dtype)."},
    {NULL, NULL, 0, NULL},
};

static PyGetSetDef Segment_getset[] = {
    {"step", (getter)Segment_get_step, NULL, "physics steps flown", NULL},
    {"cruising", (getter)Segment_get_cruising, NULL, "the take-off climb is over", NULL},
    {"effort", (getter)Segment_get_effort, NULL, "control effort so far, N s", NULL},
    {"path_length", (getter)Segment_get_path_length, NULL, "horizontal path flown, m", NULL},
    {"path_length_3d", (getter)Segment_get_path_length_3d, NULL, "path flown in 3-D, m", NULL},
    {"min_clear", (getter)Segment_get_min_clear, NULL, "smallest clearance (static, moving)", NULL},
    {"collisions", (getter)Segment_get_collisions, NULL, "contact events", NULL},
    {"first_hit", (getter)Segment_get_first_hit, NULL, "(obstacle, step, x, y) of the first contact, or None", NULL},
    {"detail", (getter)Segment_get_detail, NULL, "why it diverged: (kind, *values), or None", NULL},
    {NULL, NULL, NULL, NULL, NULL},
};

static PyTypeObject SegmentType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "quadplan.flight._fastctl.Segment",
    .tp_basicsize = sizeof(Segment),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "The compiled physics segment (see quadplan.flight.sim._PySegment, its reference).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Segment_init,
    .tp_dealloc = (destructor)Segment_dealloc,
    .tp_methods = Segment_methods,
    .tp_getset = Segment_getset,
};

/* bind_mujoco(mj_version, mj_step, mj_geomDistance): addresses of the loaded library's functions.
 * True when that library is the version of the headers this was compiled with (else nothing is bound). */
static PyObject *bind_mujoco(PyObject *self, PyObject *args) {
    PyObject *a_version, *a_step, *a_distance;
    if (!PyArg_ParseTuple(args, "OOO", &a_version, &a_step, &a_distance)) return NULL;
    void *v = PyLong_AsVoidPtr(a_version), *st = PyLong_AsVoidPtr(a_step), *gd = PyLong_AsVoidPtr(a_distance);
    if (PyErr_Occurred()) return NULL;
    if (v == NULL || st == NULL || gd == NULL) Py_RETURN_FALSE;
    int (*version)(void) = (int (*)(void))v;
    if (version() != mjVERSION_HEADER) Py_RETURN_FALSE;
    p_mj_version = version;
    p_mj_step = (void (*)(const mjModel *, mjData *))st;
    p_mj_geomDistance = (mjtNum (*)(const mjModel *, mjData *, int, int, mjtNum, mjtNum *))gd;
    Py_RETURN_TRUE;
}

static PyMethodDef module_methods[] = {
    {"bind_mujoco", bind_mujoco, METH_VARARGS,
     "bind_mujoco(mj_version, mj_step, mj_geomDistance) -> bool: the functions the segment calls."},
    {NULL, NULL, 0, NULL},
};

static int add_segment(PyObject *m) {
    for (int i = 0; i < R_NREASON; i++)
        if ((REASONS[i] = PyUnicode_InternFromString(REASON_NAMES[i])) == NULL) return -1;
    if (PyType_Ready(&SegmentType) < 0) return -1;
    Py_INCREF(&SegmentType);
    if (PyModule_AddObject(m, "Segment", (PyObject *)&SegmentType) < 0) {
        Py_DECREF(&SegmentType);
        return -1;
    }
    return PyModule_AddIntConstant(m, "MJ_VERSION_HEADER", mjVERSION_HEADER);
}
#else
static PyMethodDef module_methods[] = {{NULL, NULL, 0, NULL}};
static int add_segment(PyObject *m) { return 0; }
#endif

static int put(PyObject *d, const char *key, PyObject *v) {   /* d[key] = v, v's reference taken */
    int r = v ? PyDict_SetItemString(d, key, v) : -1;
    Py_XDECREF(v);
    return r;
}

/* {structure: (sizeof, {field: offsetof})} as this compiler laid out segment_layout.py's structures. */
static PyObject *compiled_layout(void) {
    PyObject *out = PyDict_New(), *fields = NULL;
    if (out == NULL) return NULL;
#define STRUCT(name, type)                                                                        \
    if ((fields = PyDict_New()) == NULL ||                                                        \
        put(out, #name, Py_BuildValue("(nN)", (Py_ssize_t)sizeof(type), fields)) < 0) goto fail;
#define FIELD(type, f) if (put(fields, #f, PyLong_FromSsize_t((Py_ssize_t)offsetof(type, f))) < 0) goto fail;
    QP_LAYOUT(STRUCT, FIELD)
#undef STRUCT
#undef FIELD
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}

static struct PyModuleDef fastctl_module = {
    PyModuleDef_HEAD_INIT, "_fastctl", "Compiled fast paths of quadplan.flight.control and quadplan.flight.sim.", -1,
    module_methods,
};

PyMODINIT_FUNC PyInit__fastctl(void) {
    if (PyType_Ready(&StepperType) < 0) return NULL;
    PyObject *m = PyModule_Create(&fastctl_module);
    if (m == NULL) return NULL;
    Py_INCREF(&StepperType);
    if (PyModule_AddObject(m, "Stepper", (PyObject *)&StepperType) < 0) {
        Py_DECREF(&StepperType);
        Py_DECREF(m);
        return NULL;
    }
    PyObject *layout = compiled_layout();
    if (layout == NULL || PyModule_AddObject(m, "LAYOUT", layout) < 0) {
        Py_XDECREF(layout);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddStringConstant(m, "LAYOUT_DIGEST", QP_LAYOUT_DIGEST) < 0 || add_segment(m) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
