/* Compiled per-sample kernel of neuro_mrac.core.mlp.
 *
 * The numpy methods of MLP are the reference; this module computes the same
 * equations on the same buffers, with no allocation and one Python call per
 * step instead of ~5-12 numpy calls (each ~0.5 us of overhead on 5-30 numbers).
 * Element-wise operations are done in numpy's order, so only the sums of the
 * dot products and tanh itself may differ from numpy, in the last bits.
 *
 * Layout (mlp.py): params = [W1 | b1] (h x (n+1), row-major) then [W2 | b2]
 * (m x (h+1)); grad and velocity alike; xa = [x; 1], aa = [a1; 1].
 *
 * A single-output network (m = 1) takes its output sensitivity as a float
 * (backward, train_step, normalised_step), on the code path it always had; a
 * network of m outputs reads it from its s2 buffer (backward_s2, train_step_s2).
 * forward and input_jacobian serve both.
 *
 * SOURCE_SHA256 is the SHA-256 of this file as it was compiled (setup.py passes it):
 * mlp.py refuses a module built from another version of this file.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <string.h>

enum { B_PARAMS, B_VELOCITY, B_GRAD, B_XA, B_AA, B_D1, B_OUT, B_S1, B_S2, N_BUFFERS };
static const char *BUFFER_NAMES[N_BUFFERS] = {
    "params", "velocity", "grad", "xa", "aa", "d1", "out", "s1", "s2"};

#ifndef NEURO_MRAC_KERNEL_SOURCE_SHA256
#define NEURO_MRAC_KERNEL_SOURCE_SHA256 ""
#endif

typedef struct {
    PyObject_HEAD
    Py_buffer views[N_BUFFERS];
    int held;
    int ready;   /* every view held and checked: the methods may use the pointers */
    Py_ssize_t n, h, m, size;
    double *p, *v, *g, *xa, *aa, *d1, *out, *s1, *s2;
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

/* Net(params, velocity, grad, xa, aa, d1, out, s1, n_in, hidden[, n_out, s2]): views of
 * an MLP's buffers; n_out defaults to 1, s2 (n_out values) is needed when n_out > 1. */
static int Net_init(Net *self, PyObject *args, PyObject *kwds) {
    PyObject *objs[N_BUFFERS];
    Py_ssize_t n, h, m = 1;
    if (self->held) {
        PyErr_SetString(PyExc_RuntimeError, "Net is already initialised");
        return -1;
    }
    if (kwds && PyDict_Size(kwds) > 0) {
        PyErr_SetString(PyExc_TypeError, "Net takes no keyword arguments");
        return -1;
    }
    objs[B_S2] = NULL;
    if (!PyArg_ParseTuple(args, "OOOOOOOOnn|nO", &objs[0], &objs[1], &objs[2], &objs[3],
                          &objs[4], &objs[5], &objs[6], &objs[7], &n, &h, &m, &objs[B_S2]))
        return -1;
    if (n < 1 || h < 1 || m < 1) {
        PyErr_SetString(PyExc_ValueError, "n_in, hidden and n_out must be >= 1");
        return -1;
    }
    if (m > 1 && objs[B_S2] == NULL) {
        PyErr_SetString(PyExc_TypeError, "a Net of n_out > 1 needs its s2 buffer");
        return -1;
    }
    const Py_ssize_t size = h * (n + 1) + m * (h + 1);
    const Py_ssize_t want[N_BUFFERS] = {size, size, size, n + 1, h + 1, h, m, h, m};
    const int given = objs[B_S2] == NULL ? N_BUFFERS - 1 : N_BUFFERS;
    for (int i = 0; i < given; i++) {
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
                                &self->d1, &self->out, &self->s1, &self->s2};
    self->s2 = NULL;
    for (int i = 0; i < given; i++) *ptrs[i] = (double *)self->views[i].buf;
    self->n = n;
    self->h = h;
    self->m = m;
    self->size = size;
    self->ready = 1;
    return 0;
}

/* a1 = tanh([W1|b1] [x;1]), d1 = 1 - a1*a1; returns [W2|b2], the rows after [W1|b1]. */
static inline const double *hidden_layer(Net *s) {
    const Py_ssize_t n1 = s->n + 1, h = s->h;
    const double *row = s->p;
    for (Py_ssize_t i = 0; i < h; i++, row += n1) {
        double z = 0.0;
        for (Py_ssize_t j = 0; j < n1; j++) z += row[j] * s->xa[j];
        const double a = tanh(z);
        s->aa[i] = a;
        s->d1[i] = 1.0 - a * a;
    }
    return row;
}

/* The hidden layer, then out = [W2|b2] [a1;1] (one output). */
static double forward(Net *s) {
    const Py_ssize_t h = s->h;
    const double *row = hidden_layer(s);
    double o = 0.0;
    for (Py_ssize_t j = 0; j <= h; j++) o += row[j] * s->aa[j];
    s->out[0] = o;
    return o;
}

/* forward of m outputs: the hidden layer, then out_k = [W2|b2]_k [a1;1]. */
static void forward_m(Net *s) {
    const Py_ssize_t h = s->h;
    const double *row = hidden_layer(s);
    for (Py_ssize_t k = 0; k < s->m; k++, row += h + 1) {
        double o = 0.0;
        for (Py_ssize_t j = 0; j <= h; j++) o += row[j] * s->aa[j];
        s->out[k] = o;
    }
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

/* backward of m outputs, dF/d(out) = scale * s2 (s2 scaled in place, as numpy does):
 * s1 = (W2^T s2) * d1, G2 = s2 [a1;1]^T, G1 = s1 [x;1]^T. */
static void backward_m(Net *s, double scale) {
    const Py_ssize_t n1 = s->n + 1, h = s->h, m = s->m;
    const double *w2 = s->p + h * n1;
    double *g2 = s->g + h * n1, *g1 = s->g;
    for (Py_ssize_t k = 0; k < m; k++) s->s2[k] *= scale;
    for (Py_ssize_t i = 0; i < h; i++) {
        double t = 0.0;
        for (Py_ssize_t k = 0; k < m; k++) t += w2[k * (h + 1) + i] * s->s2[k];
        s->s1[i] = t;
    }
    for (Py_ssize_t k = 0; k < m; k++)
        for (Py_ssize_t j = 0; j <= h; j++) g2[k * (h + 1) + j] = s->s2[k] * s->aa[j];
    for (Py_ssize_t i = 0; i < h; i++) {
        s->s1[i] *= s->d1[i];
        const double si = s->s1[i];
        for (Py_ssize_t j = 0; j < n1; j++) g1[i * n1 + j] = si * s->xa[j];
    }
}

/* Eq 8: dW(k) = gamma dW(k-1) - grad (grad already carries (1-gamma) alpha); W += dW. */
static void momentum_update(Net *s, double momentum) {
    const Py_ssize_t size = s->size;
    for (Py_ssize_t i = 0; i < size; i++) {
        double v = s->v[i] * momentum;
        v -= s->g[i];
        s->v[i] = v;
        s->p[i] += v;
    }
}

/* 0 if a call got `want` arguments; else a TypeError naming the call. */
static int check_nargs(Py_ssize_t nargs, Py_ssize_t want, const char *name) {
    if (nargs == want) return 0;
    PyErr_Format(PyExc_TypeError, "%s takes %zd arguments, got %zd", name, want, nargs);
    return -1;
}

/* out[0 .. count) = the integers args[0 .. count), or -1 with the conversion's error. */
static int ssize_args(PyObject *const *args, Py_ssize_t count, Py_ssize_t *out) {
    for (Py_ssize_t i = 0; i < count; i++) {
        out[i] = PyLong_AsSsize_t(args[i]);
        if (out[i] == -1 && PyErr_Occurred()) return -1;
    }
    return 0;
}

static int float_args(PyObject *const *args, Py_ssize_t nargs, Py_ssize_t want,
                      const char *name, double *out) {
    if (check_nargs(nargs, want, name) < 0) return -1;
    for (Py_ssize_t i = 0; i < want; i++) {
        out[i] = PyFloat_AsDouble(args[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    return 0;
}

/* 0 if the Net has one output (a float s2 is its whole sensitivity); else a ValueError. */
static int check_single(Net *self, const char *name) {
    if (self->m == 1) return 0;
    PyErr_Format(PyExc_ValueError, "%s takes the float s2 of a single-output Net; this one "
                 "has %zd outputs (%s_s2 reads them from s2)", name, self->m, name);
    return -1;
}

/* forward() -> out (one output) or None (m outputs, in the out buffer). */
static PyObject *Net_forward(Net *self, PyObject *Py_UNUSED(ignored)) {
    if (check_ready(self) < 0) return NULL;
    if (self->m == 1) return PyFloat_FromDouble(forward(self));
    forward_m(self);
    Py_RETURN_NONE;
}

/* backward(s2): the flat gradient for dF/d(out) = s2, into grad. */
static PyObject *Net_backward(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[1];
    if (check_ready(self) < 0) return NULL;
    if (check_single(self, "backward") < 0) return NULL;
    if (float_args(args, nargs, 1, "backward", a) < 0) return NULL;
    backward(self, a[0]);
    Py_RETURN_NONE;
}

/* train_step(s2, momentum): s2 already times (1 - momentum) alpha; MLP.train_step. */
static PyObject *Net_train_step(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[2];
    if (check_ready(self) < 0) return NULL;
    if (check_single(self, "train_step") < 0) return NULL;
    if (float_args(args, nargs, 2, "train_step", a) < 0) return NULL;
    backward(self, a[0]);
    momentum_update(self, a[1]);
    Py_RETURN_NONE;
}

/* 0 if the Net holds an s2 buffer; else a ValueError. */
static int check_s2(Net *self, const char *name) {
    if (self->s2) return 0;
    PyErr_Format(PyExc_ValueError, "%s needs the Net's s2 buffer (Net(..., n_out, s2))", name);
    return -1;
}

/* backward_s2(scale): grad for dF/d(out) = scale * s2 (MLP.backward, any n_out). */
static PyObject *Net_backward_s2(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[1];
    if (check_ready(self) < 0 || check_s2(self, "backward_s2") < 0) return NULL;
    if (float_args(args, nargs, 1, "backward_s2", a) < 0) return NULL;
    backward_m(self, a[0]);
    Py_RETURN_NONE;
}

/* train_step_s2(scale, momentum): backward_s2(scale), then the eq 8 momentum step. */
static PyObject *Net_train_step_s2(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[2];
    if (check_ready(self) < 0 || check_s2(self, "train_step_s2") < 0) return NULL;
    if (float_args(args, nargs, 2, "train_step_s2", a) < 0) return NULL;
    backward_m(self, a[0]);
    momentum_update(self, a[1]);
    Py_RETURN_NONE;
}

/* A C-contiguous view of `obj` holding exactly `count` float64 values (`flags` adds
 * PyBUF_WRITABLE for an output), or -1 with a ValueError naming `what`. */
static int get_doubles(PyObject *obj, Py_buffer *b, int flags, Py_ssize_t count,
                       const char *what) {
    if (PyObject_GetBuffer(obj, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | flags) < 0) return -1;
    if (b->itemsize != 8 || !b->format || strcmp(b->format, "d") != 0 || b->len != count * 8) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "%s must be %zd contiguous float64 values", what, count);
        return -1;
    }
    return 0;
}

/* The column indices `cols` (int64, each in [0, n)) into a fresh view; -1 with an error. */
static int get_columns(PyObject *obj, Py_buffer *b, Py_ssize_t n, const char *name) {
    if (PyObject_GetBuffer(obj, b, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return -1;
    if (b->itemsize != 8 || !b->format || strlen(b->format) != 1
        || !strchr("lq", b->format[0]) || b->len < 8) {
        PyBuffer_Release(b);
        PyErr_Format(PyExc_ValueError, "%s: the inputs must be one or more contiguous int64 "
                     "indices", name);
        return -1;
    }
    const long long *c = (const long long *)b->buf;
    for (Py_ssize_t j = 0; j < b->len / 8; j++) {
        if (c[j] < 0 || c[j] >= n) {
            PyErr_Format(PyExc_ValueError, "%s: input index %lld is not an index into the "
                         "%zd inputs", name, c[j], n);
            PyBuffer_Release(b);
            return -1;
        }
    }
    return 0;
}

/* J[k][c] = sum_i W2[k][i] d1[i] W1[i][cols[c]]: d out_k / d x_cols[c] (section 2.6), for
 * W1 rows of stride `w1_stride`, W2 rows of stride `w2_stride`. */
static void jacobian(const double *W1, Py_ssize_t w1_stride, const double *W2,
                     Py_ssize_t w2_stride, const double *d1, Py_ssize_t h, Py_ssize_t m,
                     const long long *cols, Py_ssize_t r, double *J) {
    for (Py_ssize_t k = 0; k < m; k++)
        for (Py_ssize_t c = 0; c < r; c++) {
            double t = 0.0;
            for (Py_ssize_t i = 0; i < h; i++)
                t += W2[k * w2_stride + i] * d1[i] * W1[i * w1_stride + cols[c]];
            J[k * r + c] = t;
        }
}

/* input_jacobian(cols, out): out (m x len(cols), row-major) = d out / d x[cols] at the last
 * forward pass (MLP.input_jacobian). */
static PyObject *Net_input_jacobian(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer cb, ob;
    if (check_ready(self) < 0) return NULL;
    if (check_nargs(nargs, 2, "input_jacobian") < 0) return NULL;
    if (get_columns(args[0], &cb, self->n, "input_jacobian") < 0) return NULL;
    const Py_ssize_t r = cb.len / 8;
    if (get_doubles(args[1], &ob, PyBUF_WRITABLE, self->m * r, "out") < 0) {
        PyBuffer_Release(&cb);
        return NULL;
    }
    const Py_ssize_t n1 = self->n + 1;
    jacobian(self->p, n1, self->p + self->h * n1, self->h + 1, self->d1, self->h, self->m,
             (const long long *)cb.buf, r, (double *)ob.buf);
    PyBuffer_Release(&cb);
    PyBuffer_Release(&ob);
    Py_RETURN_NONE;
}

/* normalised_step(error, gain, step, delta, momentum): identifier.normalised_step. */
static PyObject *Net_normalised_step(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[5];
    if (check_ready(self) < 0) return NULL;
    if (check_single(self, "normalised_step") < 0) return NULL;
    if (float_args(args, nargs, 5, "normalised_step", a) < 0) return NULL;
    const double error = a[0], gain = a[1], step = a[2], delta = a[3], momentum = a[4];
    const Py_ssize_t size = self->size;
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
    const Py_ssize_t n = self->n, h = self->h, m = self->m, size = self->size;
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
    /* W2 then b2: [W2 | b2] is m rows of h + 1 */
    const double *l2 = p + h * (n + 1);
    for (Py_ssize_t k = 0; k < m; k++)
        for (Py_ssize_t j = 0; j < h; j++) *o++ = l2[k * (h + 1) + j];
    for (Py_ssize_t k = 0; k < m; k++) *o++ = l2[k * (h + 1) + h];
    PyBuffer_Release(&b);
    Py_RETURN_NONE;
}

static PyMethodDef Net_methods[] = {
    {"forward", (PyCFunction)Net_forward, METH_NOARGS,
     "forward() -> out (one output; None for n_out > 1: see out): the network at xa, "
     "keeping a1 and d1 (MLP.forward)."},
    {"backward", (PyCFunction)(void (*)(void))Net_backward, METH_FASTCALL,
     "backward(s2): grad for dF/d(out) = s2, one output (MLP.backward)."},
    {"train_step", (PyCFunction)(void (*)(void))Net_train_step, METH_FASTCALL,
     "train_step(s2, momentum): backward, then the eq 8 momentum step (one output)."},
    {"backward_s2", (PyCFunction)(void (*)(void))Net_backward_s2, METH_FASTCALL,
     "backward_s2(scale): grad for dF/d(out) = scale * s2 (s2 scaled in place)."},
    {"train_step_s2", (PyCFunction)(void (*)(void))Net_train_step_s2, METH_FASTCALL,
     "train_step_s2(scale, momentum): backward_s2, then the eq 8 momentum step."},
    {"input_jacobian", (PyCFunction)(void (*)(void))Net_input_jacobian, METH_FASTCALL,
     "input_jacobian(cols, out): d out / d x[cols] at the last forward (MLP.input_jacobian)."},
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
    .tp_doc = "Views of one MLP's buffers and its per-sample steps.",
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
    if (check_nargs(nargs, 6, "payload_jacobian") < 0) return NULL;
    Py_ssize_t ints[3];
    if (ssize_args(args + 1, 3, ints) < 0) return NULL;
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

/* payload_jacobians(payload, h, n, m, cols, u_n, x, jac, pred): the m-output identifier
 * network of a weights payload (W1 (h x n), b1, W2 (m x h), b2, x (n), then anything) at
 * its regressor with entry cols[j] set to u_n[j] (payload_jacobian for m outputs and r =
 * len(cols) inputs): jac (m x r, row-major) = W2 diag(1 - a1^2) W1[:, cols] and
 * pred = W2 a1 + b2, a1 = tanh(W1 x + b1). The completed regressor is written into x. */
static PyObject *payload_jacobians(PyObject *Py_UNUSED(mod), PyObject *const *args,
                                   Py_ssize_t nargs) {
    if (check_nargs(nargs, 9, "payload_jacobians") < 0) return NULL;
    Py_ssize_t ints[3];
    if (ssize_args(args + 1, 3, ints) < 0) return NULL;
    const Py_ssize_t h = ints[0], n = ints[1], m = ints[2];
    if (h < 1 || n < 1 || m < 1) {
        PyErr_Format(PyExc_ValueError, "payload_jacobians: h = %zd, n = %zd and m = %zd must "
                     "be >= 1", h, n, m);
        return NULL;
    }
    Py_buffer pb, cb, ub, xb, jb, yb;
    PyObject *result = NULL;
    Py_ssize_t r = 0;
    const Py_ssize_t need = h * n + h + m * h + m + n;
    if (PyObject_GetBuffer(args[0], &pb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (pb.itemsize != 8 || !pb.format || strcmp(pb.format, "d") != 0 || pb.len < need * 8) {
        PyErr_Format(PyExc_ValueError, "payload_jacobians: the payload must hold at least "
                     "%zd contiguous float64 values", need);
        goto release_p;
    }
    if (get_columns(args[4], &cb, n, "payload_jacobians") < 0) goto release_p;
    r = cb.len / 8;
    if (get_doubles(args[5], &ub, 0, r, "u_n") < 0) goto release_c;
    if (get_doubles(args[6], &xb, PyBUF_WRITABLE, n, "x") < 0) goto release_u;
    if (get_doubles(args[7], &jb, PyBUF_WRITABLE, m * r, "jac") < 0) goto release_x;
    if (get_doubles(args[8], &yb, PyBUF_WRITABLE, m, "pred") < 0) goto release_j;
    {
        const double *W1 = (const double *)pb.buf, *b1 = W1 + h * n, *W2 = b1 + h;
        const double *b2 = W2 + m * h, *x_src = b2 + m, *u_n = (const double *)ub.buf;
        const long long *cols = (const long long *)cb.buf;
        double *x = (double *)xb.buf, *J = (double *)jb.buf, *pred = (double *)yb.buf;
        memcpy(x, x_src, (size_t)n * sizeof(double));
        for (Py_ssize_t c = 0; c < r; c++) x[cols[c]] = u_n[c];
        for (Py_ssize_t k = 0; k < m * r; k++) J[k] = 0.0;
        for (Py_ssize_t k = 0; k < m; k++) pred[k] = 0.0;
        for (Py_ssize_t i = 0; i < h; i++) {
            double z = 0.0;
            for (Py_ssize_t j = 0; j < n; j++) z += W1[i * n + j] * x[j];
            const double a = tanh(z + b1[i]), d = 1.0 - a * a;
            for (Py_ssize_t k = 0; k < m; k++) {
                pred[k] += W2[k * h + i] * a;
                for (Py_ssize_t c = 0; c < r; c++)
                    J[k * r + c] += W2[k * h + i] * d * W1[i * n + cols[c]];
            }
        }
        for (Py_ssize_t k = 0; k < m; k++) pred[k] += b2[k];
    }
    result = Py_None;
    Py_INCREF(result);
    PyBuffer_Release(&yb);
release_j:
    PyBuffer_Release(&jb);
release_x:
    PyBuffer_Release(&xb);
release_u:
    PyBuffer_Release(&ub);
release_c:
    PyBuffer_Release(&cb);
release_p:
    PyBuffer_Release(&pb);
    return result;
}

static PyMethodDef module_methods[] = {
    {"payload_jacobian", (PyCFunction)(void (*)(void))payload_jacobian, METH_FASTCALL,
     "payload_jacobian(payload, h, n, slot, u_n, x) -> (d out/d x_slot, out)."},
    {"payload_jacobians", (PyCFunction)(void (*)(void))payload_jacobians, METH_FASTCALL,
     "payload_jacobians(payload, h, n, m, cols, u_n, x, jac, pred): d out/d x[cols] (m x r) "
     "and out of an m-output identifier payload."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef moduledef = {
    PyModuleDef_HEAD_INIT, "_mlp_kernel",
    "Compiled per-sample steps of MLPs (see neuro_mrac.core.mlp).", -1,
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
