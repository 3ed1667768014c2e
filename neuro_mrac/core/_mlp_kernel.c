/* Compiled per-sample kernel of neuro_mrac.core.mlp (single-output networks).
 *
 * The numpy methods of MLP are the reference; this module computes the same
 * equations on the same buffers, with no allocation and one Python call per
 * step instead of ~5-12 numpy calls (each ~0.5 us of overhead on 5-30 numbers).
 * Element-wise operations are done in numpy's order, so only the sums of the
 * dot products and tanh itself may differ from numpy, in the last bits.
 *
 * Layout (mlp.py): params = [W1 | b1] (h x (n+1), row-major) then [W2 | b2]
 * (1 x (h+1)); grad and velocity alike; xa = [x; 1], aa = [a1; 1].
 *
 * SOURCE_SHA256 is the SHA-256 of this file as it was compiled (setup.py passes it):
 * mlp.py refuses a module built from another version of this file.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

enum { B_PARAMS, B_VELOCITY, B_GRAD, B_XA, B_AA, B_D1, B_OUT, B_S1, N_BUFFERS };
static const char *BUFFER_NAMES[N_BUFFERS] = {
    "params", "velocity", "grad", "xa", "aa", "d1", "out", "s1"};

#ifndef NEURO_MRAC_KERNEL_SOURCE_SHA256
#define NEURO_MRAC_KERNEL_SOURCE_SHA256 ""
#endif

typedef struct {
    PyObject_HEAD
    Py_buffer views[N_BUFFERS];
    int held;
    int ready;   /* every view held and checked: the methods may use the pointers */
    Py_ssize_t n, h;
    double *p, *v, *g, *xa, *aa, *d1, *out, *s1;
} Net;

static void Net_dealloc(Net *self) {
    for (int i = 0; i < self->held; i++) PyBuffer_Release(&self->views[i]);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* 0 if the object is usable; else a RuntimeError (never initialised, or init failed). */
static int check_ready(Net *self) {
    if (self->ready) return 0;
    PyErr_SetString(PyExc_RuntimeError, "Net is not initialised (Net.__init__ failed or "
                                        "was never called)");
    return -1;
}

/* Net(params, velocity, grad, xa, aa, d1, out, s1, n_in, hidden): views of an MLP's buffers. */
static int Net_init(Net *self, PyObject *args, PyObject *kwds) {
    PyObject *objs[N_BUFFERS];
    Py_ssize_t n, h;
    if (self->held) {
        PyErr_SetString(PyExc_RuntimeError, "Net is already initialised");
        return -1;
    }
    if (kwds && PyDict_Size(kwds) > 0) {
        PyErr_SetString(PyExc_TypeError, "Net takes no keyword arguments");
        return -1;
    }
    if (!PyArg_ParseTuple(args, "OOOOOOOOnn", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &objs[6], &objs[7], &n, &h))
        return -1;
    if (n < 1 || h < 1) {
        PyErr_SetString(PyExc_ValueError, "n_in and hidden must be >= 1");
        return -1;
    }
    const Py_ssize_t size = h * (n + 1) + h + 1;
    const Py_ssize_t want[N_BUFFERS] = {size, size, size, n + 1, h + 1, h, 1, h};
    for (int i = 0; i < N_BUFFERS; i++) {
        Py_buffer *b = &self->views[i];
        if (PyObject_GetBuffer(objs[i], b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
            return -1;
        self->held = i + 1;
        if (b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0
            || b->len != want[i] * 8) {
            PyErr_Format(PyExc_ValueError, "%s must be %zd contiguous float64 values",
                         BUFFER_NAMES[i], want[i]);
            return -1;
        }
    }
    double **ptrs[N_BUFFERS] = {&self->p, &self->v, &self->g, &self->xa, &self->aa,
                                &self->d1, &self->out, &self->s1};
    for (int i = 0; i < N_BUFFERS; i++) *ptrs[i] = (double *)self->views[i].buf;
    self->n = n;
    self->h = h;
    self->ready = 1;
    return 0;
}

/* a1 = tanh([W1|b1] [x;1]), d1 = 1 - a1*a1, out = [W2|b2] [a1;1]. */
static double forward(Net *s) {
    const Py_ssize_t n1 = s->n + 1, h = s->h;
    const double *row = s->p;
    for (Py_ssize_t i = 0; i < h; i++, row += n1) {
        double z = 0.0;
        for (Py_ssize_t j = 0; j < n1; j++) z += row[j] * s->xa[j];
        const double a = tanh(z);
        s->aa[i] = a;
        s->d1[i] = 1.0 - a * a;
    }
    double o = 0.0;
    for (Py_ssize_t j = 0; j <= h; j++) o += row[j] * s->aa[j];
    s->out[0] = o;
    return o;
}

/* grad = dF/dw for dF/d(out) = s2 (eq 9, 10): s1 = (W2^T s2) * d1, G^m = s^m (a^(m-1))^T. */
static void backward(Net *s, double s2) {
    const Py_ssize_t n1 = s->n + 1, h = s->h;
    const double *w2 = s->p + h * n1;
    double *g2 = s->g + h * n1, *g1 = s->g;
    for (Py_ssize_t i = 0; i < h; i++) s->s1[i] = w2[i] * s2;
    for (Py_ssize_t j = 0; j <= h; j++) g2[j] = s->aa[j] * s2;
    for (Py_ssize_t i = 0; i < h; i++) {
        s->s1[i] *= s->d1[i];
        const double si = s->s1[i];
        for (Py_ssize_t j = 0; j < n1; j++) g1[i * n1 + j] = si * s->xa[j];
    }
}

/* Eq 8: dW(k) = gamma dW(k-1) - grad (grad already carries (1-gamma) alpha); W += dW. */
static void momentum_update(Net *s, double momentum) {
    const Py_ssize_t size = s->h * (s->n + 1) + s->h + 1;
    for (Py_ssize_t i = 0; i < size; i++) {
        double v = s->v[i] * momentum;
        v -= s->g[i];
        s->v[i] = v;
        s->p[i] += v;
    }
}

static int float_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want,
                      const char *name, double *out) {
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments, got %zd", name, want, nargs);
        return -1;
    }
    for (Py_ssize_t i = 0; i < want; i++) {
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

static PyObject *Net_forward(Net *self, PyObject *Py_UNUSED(ignored)) {
    if (check_ready(self) < 0) return NULL;
    return PyFloat_FromDouble(forward(self));
}

/* backward(s2): the flat gradient for dF/d(out) = s2, into grad. */
static PyObject *Net_backward(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[1];
    if (check_ready(self) < 0) return NULL;
    if (float_args(args, nargs, 1, "backward", a) < 0) return NULL;
    backward(self, a[0]);
    Py_RETURN_NONE;
}

/* train_step(s2, momentum): s2 already times (1 - momentum) alpha; MLP.train_step. */
static PyObject *Net_train_step(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[2];
    if (check_ready(self) < 0) return NULL;
    if (float_args(args, nargs, 2, "train_step", a) < 0) return NULL;
    backward(self, a[0]);
    momentum_update(self, a[1]);
    Py_RETURN_NONE;
}

/* normalised_step(error, gain, step, delta, momentum): identifier.normalised_step. */
static PyObject *Net_normalised_step(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[5];
    if (check_ready(self) < 0) return NULL;
    if (float_args(args, nargs, 5, "normalised_step", a) < 0) return NULL;
    const double error = a[0], gain = a[1], step = a[2], delta = a[3], momentum = a[4];
    const Py_ssize_t size = self->h * (self->n + 1) + self->h + 1;
    backward(self, 1.0);
    double gg = 0.0;
    for (Py_ssize_t i = 0; i < size; i++) gg += self->g[i] * self->g[i];
    const double coef = -(1.0 - momentum) * step * error * gain / (delta + gain * gain * gg);
    for (Py_ssize_t i = 0; i < size; i++) self->g[i] *= coef;
    momentum_update(self, momentum);
    Py_RETURN_NONE;
}

/* write_weights(out): W1, b1, W2, b2 row-major and concatenated (the wire layout). */
static PyObject *Net_write_weights(Net *self, PyObject *arg) {
    Py_buffer b;
    if (check_ready(self) < 0) return NULL;
    const Py_ssize_t n = self->n, h = self->h, size = h * (n + 1) + h + 1;
    if (PyObject_GetBuffer(arg, &b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return NULL;
    if (b.itemsize != 8 || !b.format || strcmp(b.format, "d") != 0 || b.len < size * 8) {
        PyBuffer_Release(&b);
        PyErr_Format(PyExc_ValueError, "out must hold %zd contiguous float64 values", size);
        return NULL;
    }
    double *o = (double *)b.buf;
    const double *p = self->p;
    for (Py_ssize_t i = 0; i < h; i++)
        for (Py_ssize_t j = 0; j < n; j++) *o++ = p[i * (n + 1) + j];
    for (Py_ssize_t i = 0; i < h; i++) *o++ = p[i * (n + 1) + n];
    memcpy(o, p + h * (n + 1), (size_t)(h + 1) * sizeof(double));
    PyBuffer_Release(&b);
    Py_RETURN_NONE;
}

static PyMethodDef Net_methods[] = {
    {"forward", (PyCFunction)Net_forward, METH_NOARGS,
     "forward() -> out: the network at xa, keeping a1 and d1 (MLP.forward)."},
    {"backward", (PyCFunction)(void (*)(void))Net_backward, METH_FASTCALL,
     "backward(s2): grad for dF/d(out) = s2 (MLP.backward)."},
    {"train_step", (PyCFunction)(void (*)(void))Net_train_step, METH_FASTCALL,
     "train_step(s2, momentum): backward, then the eq 8 momentum step."},
    {"normalised_step", (PyCFunction)(void (*)(void))Net_normalised_step, METH_FASTCALL,
     "normalised_step(error, gain, step, delta, momentum): the NLMS-scaled eq 8 step."},
    {"write_weights", (PyCFunction)Net_write_weights, METH_O,
     "write_weights(out): the wire layout W1, b1, W2, b2 (MLP.write_weights)."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject NetType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "neuro_mrac.core._mlp_kernel.Net",
    .tp_basicsize = sizeof(Net),
    .tp_dealloc = (destructor)Net_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Views of one single-output MLP's buffers and its per-sample steps.",
    .tp_methods = Net_methods,
    .tp_init = (initproc)Net_init,
    .tp_new = PyType_GenericNew,
};

/* payload_jacobian(payload, h, n, slot, u_n, x) -> (d out / d x_slot, out):
 * the identifier network of a weights payload (W1, b1, W2, b2, x) at its regressor
 * with entry `slot` set to u_n (Sensitivity.jacobian, section 2.6): with
 * a1 = tanh(W1 x + b1), d out/d x_slot = sum_i W2_i (1 - a1_i^2) W1_i,slot and
 * out = W2 a1 + b2. The completed regressor is written into x. */
static PyObject *payload_jacobian(PyObject *Py_UNUSED(m), PyObject *const *args, Py_ssize_t nargs) {
    if (nargs != 6) {
        PyErr_Format(PyExc_TypeError, "payload_jacobian takes 6 arguments, got %zd", nargs);
        return NULL;
    }
    Py_ssize_t ints[3];
    for (int i = 0; i < 3; i++) {
        ints[i] = PyLong_AsSsize_t(args[1 + i]);
        if (ints[i] == -1 && PyErr_Occurred()) return NULL;
    }
    const Py_ssize_t h = ints[0], n = ints[1], slot = ints[2];
    const double u_n = PyFloat_AsDouble(args[4]);
    if (u_n == -1.0 && PyErr_Occurred()) return NULL;
    if (h < 1 || n < 1) {
        PyErr_Format(PyExc_ValueError, "payload_jacobian: h = %zd and n = %zd must be >= 1", h, n);
        return NULL;
    }
    if (slot < 0 || slot >= n) {
        PyErr_Format(PyExc_ValueError, "payload_jacobian: u_slot index %zd is not an index "
                     "into the %zd-entry regressor", slot, n);
        return NULL;
    }
    Py_buffer pb, xb;
    if (PyObject_GetBuffer(args[0], &pb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (PyObject_GetBuffer(args[5], &xb, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    const Py_ssize_t need = h * (n + 2) + 1 + n;
    if (pb.itemsize != 8 || !pb.format || strcmp(pb.format, "d") != 0 || pb.len < need * 8
        || xb.itemsize != 8 || !xb.format || strcmp(xb.format, "d") != 0 || xb.len != n * 8) {
        PyBuffer_Release(&pb);
        PyBuffer_Release(&xb);
        PyErr_SetString(PyExc_ValueError, "payload_jacobian: payload or x has the wrong size");
        return NULL;
    }
    const double *W1 = (const double *)pb.buf, *b1 = W1 + h * n, *w2 = b1 + h;
    const double b2 = w2[h], *x_src = w2 + h + 1;
    double *x = (double *)xb.buf;
    memcpy(x, x_src, (size_t)n * sizeof(double));
    x[slot] = u_n;
    double jac = 0.0, out = 0.0;
    for (Py_ssize_t i = 0; i < h; i++) {
        double z = 0.0;
        for (Py_ssize_t j = 0; j < n; j++) z += W1[i * n + j] * x[j];
        const double a = tanh(z + b1[i]);
        out += w2[i] * a;
        jac += (1.0 - a * a) * w2[i] * W1[i * n + slot];
    }
    PyBuffer_Release(&pb);
    PyBuffer_Release(&xb);
    return Py_BuildValue("(dd)", jac, out + b2);
}

static PyMethodDef module_methods[] = {
    {"payload_jacobian", (PyCFunction)(void (*)(void))payload_jacobian, METH_FASTCALL,
     "payload_jacobian(payload, h, n, slot, u_n, x) -> (d out/d x_slot, out)."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef moduledef = {
    PyModuleDef_HEAD_INIT, "_mlp_kernel",
    "Compiled per-sample steps of single-output MLPs (see neuro_mrac.core.mlp).", -1,
    module_methods};

PyMODINIT_FUNC PyInit__mlp_kernel(void) {
    if (PyType_Ready(&NetType) < 0) return NULL;
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    Py_INCREF(&NetType);
    if (PyModule_AddObject(m, "Net", (PyObject *)&NetType) < 0) {
        Py_DECREF(&NetType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddStringConstant(m, "SOURCE_SHA256", NEURO_MRAC_KERNEL_SOURCE_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
