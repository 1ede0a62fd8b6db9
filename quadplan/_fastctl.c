/*
 * quadplan._fastctl: the cascaded controller of quadplan/control.py, compiled.
 *
 * control.py is the reference and the documentation; this file repeats its arithmetic operation for
 * operation, in the same order, so that both give the same rotor thrusts to the last bit
 * (tests/test_fastctl.py checks it). Built with -ffp-contract=off so that no multiply-add is fused.
 *
 * Why it exists: the inner loop runs at the physics rate (500 Hz). In Python it costs more than the
 * MuJoCo step itself; here a step is one call with no arguments: the stepper reads the state straight
 * from MjData's qpos / qvel / sensordata arrays and writes the thrusts into ctrl.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>

#define GRAVITY 9.81
#define NPARAM 45

typedef struct {
    PyObject_HEAD
    Py_buffer qpos, qvel, sens, ctrl;
    int have_buffers;
    Py_ssize_t qa, va, quat_adr, gyro_adr, ctrl0;
    long outer_every, inner_every, tick;
    double dt_outer, dt_inner, mass, ix, iy, iz, lo, hi;
    double ainv[16];
    double kp_xy, kp_z, kv_xy, ki_xy, kv_z, ki_z, v_max_xy, v_max_z, tan_tilt;
    double kq_rp, kq_yaw, rr, ry, kw_rp, ki_rp, kw_yaw, ki_yaw, lim;
    /* state */
    double iv[3], iw[3], qd[4], thrust, cmd[4], vel_sp[3];
    /* target */
    int has_target, position_mode;
    double t_z, t_yaw, t_a, t_b;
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
        vx = c->kp_xy * (c->t_a - pos[0]);
        vy = c->kp_xy * (c->t_b - pos[1]);
        double n = sqrt(vx * vx + vy * vy);
        if (n > c->v_max_xy) {
            vx = vx * c->v_max_xy / n;
            vy = vy * c->v_max_xy / n;
        }
    } else {
        vx = c->t_a;
        vy = c->t_b;
    }
    double vz = clamp(c->kp_z * (c->t_z - pos[2]), -c->v_max_z, c->v_max_z);
    double dt = c->dt_outer;
    double ex = vx - vel[0], ey = vy - vel[1], ez = vz - vel[2];
    double lim = c->lim;
    c->iv[0] = clamp(c->iv[0] + ex * dt, -lim, lim);
    c->iv[1] = clamp(c->iv[1] + ey * dt, -lim, lim);
    c->iv[2] = clamp(c->iv[2] + ez * dt, -lim, lim);
    double ax = c->kv_xy * ex + c->ki_xy * c->iv[0];
    double ay = c->kv_xy * ey + c->ki_xy * c->iv[1];
    double az = c->kv_z * ez + c->ki_z * c->iv[2];

    double fz = az + GRAVITY;
    if (0.2 * GRAVITY > fz) fz = 0.2 * GRAVITY;       /* max(az + G, 0.2 G) */
    double a_xy_max = fz * c->tan_tilt;
    double n = sqrt(ax * ax + ay * ay);
    if (n > a_xy_max) {
        ax = ax * a_xy_max / n;
        ay = ay * a_xy_max / n;
    }
    c->vel_sp[0] = vx; c->vel_sp[1] = vy; c->vel_sp[2] = vz;

    double fn = sqrt(ax * ax + ay * ay + fz * fz);
    double b3[3] = {ax / fn, ay / fn, fz / fn};
    double w = quat[0], x = quat[1], y = quat[2], z = quat[3];
    double bz0 = 2 * (x * z + w * y), bz1 = 2 * (y * z - w * x), bz2 = 1 - 2 * (x * x + y * y);
    double proj = fn * (b3[0] * bz0 + b3[1] * bz1 + b3[2] * bz2);
    c->thrust = c->mass * ((0.0 > proj) ? 0.0 : proj);   /* max(proj, 0.0) */
    attitude_from_thrust_and_yaw(b3, c->t_yaw, c->qd);
}

static void mix(Stepper *c, double thrust, double tx, double ty, double tz) {
    const double *a = c->ainv;
    double lo = c->lo, hi = c->hi;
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
    double wx = clip(c->kq_rp * ex, c->rr);
    double wy = clip(c->kq_rp * ey, c->rr);
    double wz = clip(c->kq_yaw * ez, c->ry);
    double p = gyro[0], q = gyro[1], r = gyro[2];
    double ix = c->ix, iy = c->iy, iz = c->iz, dt = c->dt_inner;
    double e0 = wx - p, e1 = wy - q, e2 = wz - r;
    double i0 = c->iw[0] = clip(c->iw[0] + e0 * dt, c->lim);
    double i1 = c->iw[1] = clip(c->iw[1] + e1 * dt, c->lim);
    double i2 = c->iw[2] = clip(c->iw[2] + e2 * dt, c->lim);
    double tx = ix * (c->kw_rp * e0 + c->ki_rp * i0) + (iz - iy) * q * r;
    double ty = iy * (c->kw_rp * e1 + c->ki_rp * i1) + (ix - iz) * p * r;
    double tz = iz * (c->kw_yaw * e2 + c->ki_yaw * i2) + (iy - ix) * p * q;
    mix(c, c->thrust, tx, ty, tz);
}

static PyObject *Stepper_step(Stepper *c, PyObject *Py_UNUSED(ignored)) {
    if (!c->has_target) {
        PyErr_SetString(PyExc_RuntimeError, "set_target before step");
        return NULL;
    }
    const double *qpos = (const double *)c->qpos.buf + c->qa;
    const double *qvel = (const double *)c->qvel.buf + c->va;
    const double *sens = (const double *)c->sens.buf;
    double *ctrl = (double *)c->ctrl.buf + c->ctrl0;
    const double *quat = sens + c->quat_adr, *gyro = sens + c->gyro_adr;
    if (c->tick % c->outer_every == 0) outer(c, qpos, qvel, quat);
    if (c->tick % c->inner_every == 0) inner(c, quat, gyro);
    c->tick += 1;
    for (int i = 0; i < 4; i++) ctrl[i] = c->cmd[i];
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

/* set_target(target): a control.Target (z, yaw, position | velocity) */
static PyObject *Stepper_set_target(Stepper *c, PyObject *target) {
    double z, yaw, a = 0, b = 0;
    int is_pos = 0, is_vel = 0;
    if (get_double(target, "z", &z) < 0 || get_double(target, "yaw", &yaw) < 0) return NULL;
    if (get_pair(target, "position", &a, &b, &is_pos) < 0) return NULL;
    if (!is_pos && get_pair(target, "velocity", &a, &b, &is_vel) < 0) return NULL;
    if (!is_pos && !is_vel) {
        PyErr_SetString(PyExc_ValueError, "a Target has a position or a velocity");
        return NULL;
    }
    c->t_z = z; c->t_yaw = yaw; c->t_a = a; c->t_b = b;
    c->position_mode = is_pos;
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

/* Stepper(qpos, qvel, sensordata, ctrl, (qa, va, quat_adr, gyro_adr, ctrl0), params) */
static int Stepper_init(Stepper *c, PyObject *args, PyObject *kwds) {
    PyObject *qpos, *qvel, *sens, *ctrl, *params;
    Py_ssize_t qa, va, quat_adr, gyro_adr, ctrl0;
    if (!PyArg_ParseTuple(args, "OOOO(nnnnn)O", &qpos, &qvel, &sens, &ctrl, &qa, &va, &quat_adr, &gyro_adr,
                          &ctrl0, &params))
        return -1;
    PyObject *seq = PySequence_Fast(params, "params must be a sequence");
    if (seq == NULL) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != NPARAM) {
        PyErr_Format(PyExc_ValueError, "expected %d parameters", NPARAM);
        Py_DECREF(seq);
        return -1;
    }
    double p[NPARAM];
    for (int i = 0; i < NPARAM; i++) {
        p[i] = PyFloat_AsDouble(PySequence_Fast_GET_ITEM(seq, i));
    }
    Py_DECREF(seq);
    if (PyErr_Occurred()) return -1;
    if (take_buffer(qpos, &c->qpos, 0, "qpos") < 0) return -1;
    if (take_buffer(qvel, &c->qvel, 0, "qvel") < 0) { PyBuffer_Release(&c->qpos); return -1; }
    if (take_buffer(sens, &c->sens, 0, "sensordata") < 0) {
        PyBuffer_Release(&c->qpos); PyBuffer_Release(&c->qvel); return -1;
    }
    if (take_buffer(ctrl, &c->ctrl, 1, "ctrl") < 0) {
        PyBuffer_Release(&c->qpos); PyBuffer_Release(&c->qvel); PyBuffer_Release(&c->sens); return -1;
    }
    c->have_buffers = 1;
    if (qa < 0 || qa + 3 > c->qpos.len / 8 || va < 0 || va + 3 > c->qvel.len / 8 || quat_adr < 0 ||
        quat_adr + 4 > c->sens.len / 8 || gyro_adr < 0 || gyro_adr + 3 > c->sens.len / 8 || ctrl0 < 0 ||
        ctrl0 + 4 > c->ctrl.len / 8) {
        PyErr_SetString(PyExc_IndexError, "an address is outside its array");
        return -1;
    }
    c->qa = qa; c->va = va; c->quat_adr = quat_adr; c->gyro_adr = gyro_adr; c->ctrl0 = ctrl0;
    int k = 0;
    c->outer_every = (long)p[k++]; c->inner_every = (long)p[k++];
    c->dt_outer = p[k++]; c->dt_inner = p[k++]; c->mass = p[k++];
    c->ix = p[k++]; c->iy = p[k++]; c->iz = p[k++]; c->lo = p[k++]; c->hi = p[k++];
    for (int i = 0; i < 16; i++) c->ainv[i] = p[k++];
    c->kp_xy = p[k++]; c->kp_z = p[k++]; c->kv_xy = p[k++]; c->ki_xy = p[k++]; c->kv_z = p[k++];
    c->ki_z = p[k++]; c->v_max_xy = p[k++]; c->v_max_z = p[k++]; c->tan_tilt = p[k++];
    c->kq_rp = p[k++]; c->kq_yaw = p[k++]; c->rr = p[k++]; c->ry = p[k++]; c->kw_rp = p[k++];
    c->ki_rp = p[k++]; c->kw_yaw = p[k++]; c->ki_yaw = p[k++]; c->lim = p[k++];
    c->thrust = p[k++];
    if (c->outer_every < 1 || c->inner_every < 1) {
        PyErr_SetString(PyExc_ValueError, "loop periods must be >= 1 step");
        return -1;
    }
    c->tick = 0;
    for (int i = 0; i < 3; i++) { c->iv[i] = 0.0; c->iw[i] = 0.0; c->vel_sp[i] = 0.0; }
    c->qd[0] = 1.0; c->qd[1] = c->qd[2] = c->qd[3] = 0.0;
    for (int i = 0; i < 4; i++) c->cmd[i] = 0.0;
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
    .tp_name = "quadplan._fastctl.Stepper",
    .tp_basicsize = sizeof(Stepper),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The compiled controller bound to one MjData (see quadplan.control.Controller.stepper).",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Stepper_init,
    .tp_dealloc = (destructor)Stepper_dealloc,
    .tp_methods = Stepper_methods,
    .tp_getset = Stepper_getset,
};

static struct PyModuleDef fastctl_module = {
    PyModuleDef_HEAD_INIT, "_fastctl", "Compiled fast path of quadplan.control.", -1, NULL,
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
    return m;
}
