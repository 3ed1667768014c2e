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
    /* nlms's work space, allocated once at init: the m output gradients (m x size), their
     * Gram matrix (m x m), gain^T gain (m x m), the numerators (m), the errors and the
     * gain as parsed (NLMS_MAX_ERRORS and NLMS_MAX_ERRORS x m). */
    double *work;
} Net;

/* At most this many errors in one NLMS step (the plant's outputs; the schema allows 64). */
#define NLMS_MAX_ERRORS 64

static void Net_dealloc(Net *self) {
    for (int i = 0; i < self->held; i++) PyBuffer_Release(&self->views[i]);
    PyMem_Free(self->work);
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
    self->work = PyMem_Malloc((size_t)(m * size + 2 * m * m + m + NLMS_MAX_ERRORS
                                       + NLMS_MAX_ERRORS * m) * sizeof(double));
    if (!self->work) {
        PyErr_NoMemory();
        return -1;
    }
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

/* row = d out_j / d w at the last forward pass, in the params layout (eq 9, 10 for
 * dF/d(out) = unit j): the W1 part s1 [x;1]^T with s1 = W2_j * d1, the W2 part [a1;1] in
 * row j and 0 elsewhere. For one output it is backward(1.0)'s gradient, value for value. */
static void output_gradient(const Net *s, Py_ssize_t j, double *row) {
    const Py_ssize_t n1 = s->n + 1, h = s->h, m = s->m;
    const double *w2 = s->p + h * n1 + j * (h + 1);
    for (Py_ssize_t i = 0; i < h; i++) {
        const double si = w2[i] * s->d1[i];
        for (Py_ssize_t c = 0; c < n1; c++) row[i * n1 + c] = si * s->xa[c];
    }
    double *r2 = row + h * n1;
    for (Py_ssize_t c = 0; c < m * (h + 1); c++) r2[c] = 0.0;
    for (Py_ssize_t c = 0; c <= h; c++) r2[j * (h + 1) + c] = s->aa[c];
}

/* The NLMS-scaled eq 8 step on F = |e - gain d out|^2 (ne errors, gain ne x m, NULL: the
 * identity, ne = m), at the last forward pass: with G_j = d out_j / d w,
 *   dw = (1 - gamma) step sum_j c_j G_j,  c = gain^T e / (delta + |gain G|_F^2),
 * |gain G|_F^2 = sum_jl (gain^T gain)_jl <G_j, G_l>; then the momentum update. Every sum
 * starts from its first term as the single-output step always did, so for m = ne = 1 the
 * numbers are those of (-(1 - gamma) step e gain) / (delta + gain gain |g|^2) times g. */
static void nlms(Net *s, const double *e, Py_ssize_t ne, const double *gain, double step,
                 double delta, double momentum) {
    const Py_ssize_t m = s->m, size = s->size;
    double *rows = s->work, *gram = rows + m * size, *gtg = gram + m * m, *num = gtg + m * m;
    for (Py_ssize_t j = 0; j < m; j++) output_gradient(s, j, rows + j * size);
    for (Py_ssize_t j = 0; j < m; j++)
        for (Py_ssize_t l = 0; l <= j; l++) {
            const double *a = rows + j * size, *b = rows + l * size;
            double t = 0.0;
            for (Py_ssize_t i = 0; i < size; i++) t += a[i] * b[i];
            gram[j * m + l] = gram[l * m + j] = t;
        }
    const double t = -(1.0 - momentum) * step;
    double norm;
    if (gain) {
        for (Py_ssize_t j = 0; j < m; j++) {
            double acc = (t * e[0]) * gain[j];
            for (Py_ssize_t i = 1; i < ne; i++) acc += (t * e[i]) * gain[i * m + j];
            num[j] = acc;
            for (Py_ssize_t l = 0; l < m; l++) {
                double g2 = gain[j] * gain[l];
                for (Py_ssize_t i = 1; i < ne; i++) g2 += gain[i * m + j] * gain[i * m + l];
                gtg[j * m + l] = g2;
            }
        }
        norm = gtg[0] * gram[0];
        for (Py_ssize_t jl = 1; jl < m * m; jl++) norm += gtg[jl] * gram[jl];
    } else {
        for (Py_ssize_t j = 0; j < m; j++) num[j] = t * e[j];
        norm = gram[0];
        for (Py_ssize_t j = 1; j < m; j++) norm += gram[j * m + j];
    }
    const double den = delta + norm;
    for (Py_ssize_t j = 0; j < m; j++) num[j] /= den;
    for (Py_ssize_t i = 0; i < size; i++) {
        double g = rows[i] * num[0];
        for (Py_ssize_t j = 1; j < m; j++) g += rows[j * size + i] * num[j];
        s->g[i] = g;
    }
    momentum_update(s, momentum);
}

/* count floats of a sequence into out (count given: -1 for any length up to max), or -1 with
 * a TypeError / ValueError naming `what`; returns the length. */
static Py_ssize_t float_sequence(PyObject *obj, double *out, Py_ssize_t count, Py_ssize_t max,
                                 const char *what) {
    PyObject *seq = PySequence_Fast(obj, what);
    if (!seq) return -1;
    const Py_ssize_t len = PySequence_Fast_GET_SIZE(seq);
    if ((count >= 0 && len != count) || len < 1 || len > max) {
        if (count >= 0)
            PyErr_Format(PyExc_ValueError, "%s has %zd values, expected %zd", what, len, count);
        else
            PyErr_Format(PyExc_ValueError, "%s has %zd values, expected 1 to %zd", what, len,
                         max);
        Py_DECREF(seq);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < len; i++) {
        out[i] = PyFloat_AsDouble(items[i]);
        if (out[i] == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return len;
}

/* normalised_step(error, gain, step, delta, momentum): nlms of one error through a float
 * gain, for a single-output Net (MLP.normalised_step). */
static PyObject *Net_normalised_step(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[5];
    if (check_ready(self) < 0) return NULL;
    if (check_single(self, "normalised_step") < 0) return NULL;
    if (float_args(args, nargs, 5, "normalised_step", a) < 0) return NULL;
    nlms(self, &a[0], 1, &a[1], a[2], a[3], a[4]);
    Py_RETURN_NONE;
}

/* nlms(errors, gain, step, delta, momentum): the NLMS step of ne errors through the
 * ne x m gain (a flat row-major sequence; None: the identity, ne = m) (MLP.nlms). */
static PyObject *Net_nlms(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    double a[3];
    if (check_ready(self) < 0) return NULL;
    if (check_nargs(nargs, 5, "nlms") < 0) return NULL;
    for (int i = 0; i < 3; i++) {
        a[i] = PyFloat_AsDouble(args[2 + i]);
        if (a[i] == -1.0 && PyErr_Occurred()) return NULL;
    }
    const Py_ssize_t m = self->m;
    double *e = self->work + m * self->size + 2 * m * m + m, *gain = e + NLMS_MAX_ERRORS;
    const Py_ssize_t ne = float_sequence(args[0], e, args[1] == Py_None ? m : -1,
                                         NLMS_MAX_ERRORS, "nlms: errors");
    if (ne < 0) return NULL;
    if (args[1] != Py_None
        && float_sequence(args[1], gain, ne * m, ne * m, "nlms: gain") < 0) return NULL;
    nlms(self, e, ne, args[1] == Py_None ? NULL : gain, a[0], a[1], a[2]);
    Py_RETURN_NONE;
}

/* This network's W1 (h rows of n), b1, W2 (m rows of h, row k at w2_at + k w2_stride, times
 * ratios[k]) and b2 (times ratios[k]) into o (len values) at those offsets; -1 with a
 * ValueError when they do not fit. */
static int write_block_into(const Net *s, double *o, Py_ssize_t len, const Py_ssize_t *at,
                            const double *ratios) {
    const Py_ssize_t n = s->n, h = s->h, m = s->m, n1 = n + 1;
    const Py_ssize_t w1_at = at[0], b1_at = at[1], w2_at = at[2], w2_stride = at[3],
                     b2_at = at[4];
    if (w1_at < 0 || b1_at < 0 || w2_at < 0 || w2_stride < h || b2_at < 0
        || w1_at + h * n > len || b1_at + h > len || w2_at + (m - 1) * w2_stride + h > len
        || b2_at + m > len) {
        PyErr_SetString(PyExc_ValueError, "write_block: the offsets do not fit the payload "
                                          "(contiguous float64)");
        return -1;
    }
    const double *p = s->p, *l2 = p + h * n1;
    for (Py_ssize_t i = 0; i < h; i++) {
        for (Py_ssize_t c = 0; c < n; c++) o[w1_at + i * n + c] = p[i * n1 + c];
        o[b1_at + i] = p[i * n1 + n];
    }
    for (Py_ssize_t k = 0; k < m; k++) {
        for (Py_ssize_t i = 0; i < h; i++)
            o[w2_at + k * w2_stride + i] = l2[k * (h + 1) + i] * ratios[k];
        o[b2_at + k] = l2[k * (h + 1) + h] * ratios[k];
    }
    return 0;
}

/* The ratios of write_block: a float for every row, or m of them. */
static int block_ratios(PyObject *obj, Py_ssize_t m, double *ratios) {
    if (m > NLMS_MAX_ERRORS) {
        PyErr_Format(PyExc_ValueError, "write_block: at most %d outputs", NLMS_MAX_ERRORS);
        return -1;
    }
    if (PyFloat_Check(obj)) {
        for (Py_ssize_t k = 0; k < m; k++) ratios[k] = PyFloat_AS_DOUBLE(obj);
        return 0;
    }
    return float_sequence(obj, ratios, m, m, "write_block: ratios") < 0 ? -1 : 0;
}

/* write_block(payload, w1_at, b1_at, w2_at, w2_stride, b2_at, ratios): this network's W1, b1,
 * W2 and b2 (W2 and b2 rows times ratios) into a weights payload at those offsets (an
 * identifier's block of the wire's W1, b1, W2, b2; ratios a float for every row, or m). */
static PyObject *Net_write_block(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer b;
    Py_ssize_t at[5];
    double ratios[NLMS_MAX_ERRORS];
    if (check_ready(self) < 0) return NULL;
    if (check_nargs(nargs, 7, "write_block") < 0) return NULL;
    if (ssize_args(args + 1, 5, at) < 0) return NULL;
    if (block_ratios(args[6], self->m, ratios) < 0) return NULL;
    if (PyObject_GetBuffer(args[0], &b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return NULL;
    if (b.itemsize != 8 || !b.format || strcmp(b.format, "d") != 0) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "write_block: the offsets do not fit the payload "
                                          "(contiguous float64)");
        return NULL;
    }
    const int rc = write_block_into(self, (double *)b.buf, b.len / 8, at, ratios);
    PyBuffer_Release(&b);
    if (rc < 0) return NULL;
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
    {"nlms", (PyCFunction)(void (*)(void))Net_nlms, METH_FASTCALL,
     "nlms(errors, gain, step, delta, momentum): the NLMS-scaled eq 8 step of several errors "
     "through a gain matrix (None: the identity), any number of outputs (MLP.nlms)."},
    {"write_block", (PyCFunction)(void (*)(void))Net_write_block, METH_FASTCALL,
     "write_block(payload, w1_at, b1_at, w2_at, w2_stride, b2_at, ratios): W1, b1, W2, b2 "
     "into a weights payload, W2 and b2 rows times ratios."},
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

/* At most this many outputs and inputs (the plant's n and r; the schema allows 64). */
#define MAX_SIZE 64

/* Integers of a sequence into out (1 to max of them), each in [0, bound); -1 with an error. */
static Py_ssize_t index_sequence(PyObject *obj, Py_ssize_t *out, Py_ssize_t max,
                                 Py_ssize_t bound, const char *name) {
    PyObject *seq = PySequence_Fast(obj, name);
    if (!seq) return -1;
    const Py_ssize_t len = PySequence_Fast_GET_SIZE(seq);
    if (len < 1 || len > max) {
        PyErr_Format(PyExc_ValueError, "%s: %zd input indices, expected 1 to %zd", name, len,
                     max);
        Py_DECREF(seq);
        return -1;
    }
    PyObject **items = PySequence_Fast_ITEMS(seq);
    for (Py_ssize_t i = 0; i < len; i++) {
        out[i] = PyLong_AsSsize_t(items[i]);
        if (out[i] == -1 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return -1;
        }
        if (out[i] < 0 || out[i] >= bound) {
            PyErr_Format(PyExc_ValueError, "%s: u_slot index %zd is not an index into the "
                         "%zd-entry regressor", name, out[i], bound);
            Py_DECREF(seq);
            return -1;
        }
    }
    Py_DECREF(seq);
    return len;
}

/* A new list of the count doubles at v, or NULL. */
static PyObject *float_list(const double *v, Py_ssize_t count) {
    PyObject *l = PyList_New(count);
    if (!l) return NULL;
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (!f) {
            Py_DECREF(l);
            return NULL;
        }
        PyList_SET_ITEM(l, i, f);
    }
    return l;
}

/* payload_sensitivity(payload, h, nx, n, slots, u, u_offset, u_scale, y_scale, x)
 * -> (jac, pred): the identifier network of a weights payload (W1 (h x nx), b1, W2 (n x h),
 * b2, x (nx), then anything) at its regressor with entry slots[c] set to u_c normalised,
 * (u_c - u_offset_c) / u_scale_c (section 2.6), for n outputs and r = len(slots) inputs:
 * jac (n r values, row-major) = y_scale_i / u_scale_c (W2 diag(1 - a1^2) W1[:, slots])_ic,
 * dy_hat/du de-normalised, and pred (n) = W2 a1 + b2, a1 = tanh(W1 x + b1), normalised.
 * The completed regressor is written into x. The sums run over the hidden units from 0.0,
 * so one output and one input give the numbers the single-output kernel always gave. */
static PyObject *payload_sensitivity(PyObject *Py_UNUSED(mod), PyObject *const *args,
                                     Py_ssize_t nargs) {
    if (check_nargs(nargs, 10, "payload_sensitivity") < 0) return NULL;
    Py_ssize_t ints[3], slots[MAX_SIZE];
    double u[MAX_SIZE], u_off[MAX_SIZE], u_sc[MAX_SIZE], y_sc[MAX_SIZE];
    double J[MAX_SIZE * MAX_SIZE], pred[MAX_SIZE];
    if (ssize_args(args + 1, 3, ints) < 0) return NULL;
    const Py_ssize_t h = ints[0], nx = ints[1], n = ints[2];
    if (h < 1 || nx < 1 || n < 1 || n > MAX_SIZE) {
        PyErr_Format(PyExc_ValueError, "payload_sensitivity: h = %zd, nx = %zd must be >= 1 "
                     "and n = %zd within 1..%d", h, nx, n, MAX_SIZE);
        return NULL;
    }
    const Py_ssize_t r = index_sequence(args[4], slots, MAX_SIZE, nx, "payload_sensitivity");
    if (r < 0) return NULL;
    if (float_sequence(args[5], u, r, r, "payload_sensitivity: u") < 0
        || float_sequence(args[6], u_off, r, r, "payload_sensitivity: u_offset") < 0
        || float_sequence(args[7], u_sc, r, r, "payload_sensitivity: u_scale") < 0
        || float_sequence(args[8], y_sc, n, n, "payload_sensitivity: y_scale") < 0)
        return NULL;
    Py_buffer pb, xb;
    const Py_ssize_t need = h * nx + h + n * h + n + nx;
    if (PyObject_GetBuffer(args[0], &pb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (pb.itemsize != 8 || !pb.format || strcmp(pb.format, "d") != 0 || pb.len < need * 8) {
        PyBuffer_Release(&pb);
        PyErr_Format(PyExc_ValueError, "payload_sensitivity: the payload must hold at least "
                     "%zd contiguous float64 values", need);
        return NULL;
    }
    if (get_doubles(args[9], &xb, PyBUF_WRITABLE, nx, "x") < 0) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    const double *W1 = (const double *)pb.buf, *b1 = W1 + h * nx, *W2 = b1 + h;
    const double *b2 = W2 + n * h, *x_src = b2 + n;
    double *x = (double *)xb.buf;
    memcpy(x, x_src, (size_t)nx * sizeof(double));
    for (Py_ssize_t c = 0; c < r; c++) x[slots[c]] = (u[c] - u_off[c]) / u_sc[c];
    for (Py_ssize_t k = 0; k < n * r; k++) J[k] = 0.0;
    for (Py_ssize_t k = 0; k < n; k++) pred[k] = 0.0;
    for (Py_ssize_t i = 0; i < h; i++) {
        double z = 0.0;
        for (Py_ssize_t j = 0; j < nx; j++) z += W1[i * nx + j] * x[j];
        const double a = tanh(z + b1[i]), d = 1.0 - a * a;
        for (Py_ssize_t k = 0; k < n; k++) {
            pred[k] += W2[k * h + i] * a;
            for (Py_ssize_t c = 0; c < r; c++)
                J[k * r + c] += d * W2[k * h + i] * W1[i * nx + slots[c]];
        }
    }
    for (Py_ssize_t k = 0; k < n; k++) pred[k] += b2[k];
    for (Py_ssize_t k = 0; k < n; k++)
        for (Py_ssize_t c = 0; c < r; c++) J[k * r + c] = y_sc[k] / u_sc[c] * J[k * r + c];
    PyBuffer_Release(&pb);
    PyBuffer_Release(&xb);
    PyObject *jac = float_list(J, n * r), *out = float_list(pred, n);
    if (!jac || !out) {
        Py_XDECREF(jac);
        Py_XDECREF(out);
        return NULL;
    }
    return Py_BuildValue("(NN)", jac, out);
}

/* max|v| sqrt(sum (v / max|v|)^2): the 2-norm of count values `stride` apart, exactly |v|
 * for one value (no square of a tiny or huge value is formed). */
static double scaled_norm(const double *v, Py_ssize_t count, Py_ssize_t stride) {
    double top = 0.0;
    for (Py_ssize_t k = 0; k < count; k++) top = fmax(top, fabs(v[k * stride]));
    if (top == 0.0) return 0.0;
    double s = 0.0;
    for (Py_ssize_t k = 0; k < count; k++) {
        const double q = v[k * stride] / top;
        s += q * q;
    }
    return top * sqrt(s);
}

/* Rotations of one-sided (Hestenes) Jacobi until the columns of B (p x q, row-major) are
 * orthogonal: B A-rotated in place, R (q x q) the product of the rotations, so the B given
 * equals B R^T after. */
static void jacobi_columns(double *B, Py_ssize_t p, Py_ssize_t q, double *R) {
    for (Py_ssize_t i = 0; i < q * q; i++) R[i] = (i % (q + 1)) ? 0.0 : 1.0;
    for (int sweep = 0; sweep < 60; sweep++) {
        int rotated = 0;
        for (Py_ssize_t a = 0; a < q; a++)
            for (Py_ssize_t b = a + 1; b < q; b++) {
                double alpha = 0.0, beta = 0.0, gamma = 0.0;
                for (Py_ssize_t k = 0; k < p; k++) {
                    const double x = B[k * q + a], y = B[k * q + b];
                    alpha += x * x;
                    beta += y * y;
                    gamma += x * y;
                }
                if (gamma == 0.0 || fabs(gamma) <= 1e-15 * sqrt(alpha * beta)) continue;
                rotated = 1;
                const double zeta = (beta - alpha) / (2.0 * gamma);
                const double t = copysign(1.0, zeta) / (fabs(zeta) + sqrt(1.0 + zeta * zeta));
                const double c = 1.0 / sqrt(1.0 + t * t), s = c * t;
                for (Py_ssize_t k = 0; k < p; k++) {
                    const double x = B[k * q + a], y = B[k * q + b];
                    B[k * q + a] = c * x - s * y;
                    B[k * q + b] = s * x + c * y;
                }
                for (Py_ssize_t k = 0; k < q; k++) {
                    const double x = R[k * q + a], y = R[k * q + b];
                    R[k * q + a] = c * x - s * y;
                    R[k * q + b] = s * x + c * y;
                }
            }
        if (!rotated) break;
    }
}

/* x (r values) = J^+ w with J's singular values floored at floor, J n x r row-major and w
 * n values (n, r <= MAX_SIZE); 0 when every singular value is 0 with a floor of 0 (no x),
 * else 1. The steps of pseudo_inverse.jacobi_solve, value for value. */
static int solve_floored(const double *A, const double *w, Py_ssize_t n, Py_ssize_t r,
                         double floor, double *x) {
    static double B[MAX_SIZE * MAX_SIZE], R[MAX_SIZE * MAX_SIZE];
    double sigma[MAX_SIZE], t[MAX_SIZE];
    int have[MAX_SIZE];
    /* B = J (tall: J = Q S R^T) or J^T (wide: J = R S Q^T): q <= p columns */
    const int wide = r > n;
    const Py_ssize_t p = wide ? r : n, q = wide ? n : r;
    for (Py_ssize_t i = 0; i < n; i++)
        for (Py_ssize_t j = 0; j < r; j++) B[wide ? j * q + i : i * q + j] = A[i * r + j];
    jacobi_columns(B, p, q, R);
    for (Py_ssize_t j = 0; j < q; j++) {
        sigma[j] = scaled_norm(B + j, p, q);
        have[j] = sigma[j] > 0.0;
        if (have[j])
            for (Py_ssize_t k = 0; k < p; k++) B[k * q + j] /= sigma[j];
    }
    /* a zero singular value that the floor keeps needs its column of Q: the first unit
     * vector not in the span of the columns there are, made orthogonal to them */
    for (Py_ssize_t j = 0; j < q && floor > 0.0; j++) {
        for (Py_ssize_t e = 0; e < p && !have[j]; e++) {
            for (Py_ssize_t k = 0; k < p; k++) B[k * q + j] = k == e ? 1.0 : 0.0;
            for (Py_ssize_t l = 0; l < q; l++) {
                if (l == j || !have[l]) continue;
                const double proj = B[e * q + l];
                for (Py_ssize_t k = 0; k < p; k++) B[k * q + j] -= proj * B[k * q + l];
            }
            const double len = scaled_norm(B + j, p, q);
            if (len > 0.5) {
                for (Py_ssize_t k = 0; k < p; k++) B[k * q + j] /= len;
                have[j] = 1;
            }
        }
    }
    /* tall: x = R diag(1 / s) Q^T w; wide: x = Q diag(1 / s) R^T w */
    int any = 0;
    for (Py_ssize_t j = 0; j < q; j++) {
        const double s = fmax(sigma[j], floor);
        if (!have[j] || s == 0.0) {
            t[j] = 0.0;
            continue;
        }
        any = 1;
        double acc = (wide ? R[j] : B[j]) * w[0];
        for (Py_ssize_t k = 1; k < n; k++) acc += (wide ? R[k * q + j] : B[k * q + j]) * w[k];
        t[j] = acc / s;
    }
    if (!any) return 0;
    for (Py_ssize_t i = 0; i < r; i++) {
        const double *row = wide ? B + i * q : R + i * q;
        double acc = row[0] * t[0];
        for (Py_ssize_t j = 1; j < q; j++) acc += row[j] * t[j];
        x[i] = acc;
    }
    return 1;
}

/* floored_solve(J, w, n, r, floor) -> x (r values) or None: x = J^+ w with J's singular
 * values floored at floor (pseudo_inverse.floored_solve, whose reference this computes value
 * for value). J is n x r (row-major); a singular value 0 with floor 0 is left out (None
 * when all are). */
static PyObject *floored_solve(PyObject *Py_UNUSED(mod), PyObject *const *args,
                               Py_ssize_t nargs) {
    static double A[MAX_SIZE * MAX_SIZE];
    double w[MAX_SIZE], x[MAX_SIZE];
    if (check_nargs(nargs, 5, "floored_solve") < 0) return NULL;
    Py_ssize_t ints[2];
    if (ssize_args(args + 2, 2, ints) < 0) return NULL;
    const Py_ssize_t n = ints[0], r = ints[1];
    const double floor = PyFloat_AsDouble(args[4]);
    if (floor == -1.0 && PyErr_Occurred()) return NULL;
    if (n < 1 || r < 1 || n > MAX_SIZE || r > MAX_SIZE) {
        PyErr_Format(PyExc_ValueError, "floored_solve: n = %zd and r = %zd must be within "
                     "1..%d", n, r, MAX_SIZE);
        return NULL;
    }
    if (float_sequence(args[0], A, n * r, n * r, "floored_solve: J") < 0) return NULL;
    if (float_sequence(args[1], w, n, n, "floored_solve: w") < 0) return NULL;
    if (!solve_floored(A, w, n, r, floor, x)) Py_RETURN_NONE;
    return float_list(x, r);
}

/* ================================================================ the blocks' steps
 *
 * The per-sample arithmetic of the controller (controller_core.ControllerCore) and the
 * identifier (identifier.Identifier's observe), over Python lists of floats, value for
 * value what the Python steps compute: the same operations in the same order, every sum
 * from its first term. The Python classes are the reference; tests hold the two together.
 */

/* Python's min(hi, max(lo, u)) (actuator.saturate): a NaN comes out as lo. */
static inline double saturate(double u, double lo, double hi) {
    const double m = u > lo ? u : lo;
    return m < hi ? m : hi;
}

/* The sequence's floats into out (exactly count of them), or -1 with a ValueError. */
static int floats_of(PyObject *obj, double *out, Py_ssize_t count, const char *what) {
    return float_sequence(obj, out, count, count, what) < 0 ? -1 : 0;
}

static int all_finite(const double *v, Py_ssize_t count) {
    for (Py_ssize_t i = 0; i < count; i++)
        if (!isfinite(v[i])) return 0;
    return 1;
}

static double dot_from_first(const double *a, const double *b, Py_ssize_t count) {
    double acc = a[0] * b[0];
    for (Py_ssize_t i = 1; i < count; i++) acc += a[i] * b[i];
    return acc;
}

/* max|v| sqrt(sum (v / max|v|)^2) of count values (jacobian.norm). */
static double norm_of(const double *v, Py_ssize_t count) {
    double top = fabs(v[0]);
    for (Py_ssize_t i = 1; i < count; i++) top = fmax(top, fabs(v[i]));
    if (!(top > 0.0)) return top;
    double s = 0.0;
    for (Py_ssize_t i = 0; i < count; i++) {
        const double q = v[i] / top;
        s += q * q;
    }
    return top * sqrt(s);
}

/* The network at its input buffer after x (n_in values) is copied there unless it is the
 * buffer itself (MLP.forward); its outputs in s->out. */
static void forward_at(Net *s, const double *x) {
    if (x != s->xa) memcpy(s->xa, x, (size_t)s->n * sizeof(double));
    if (s->m == 1) forward(s);
    else forward_m(s);
}

/* MLP.train_step: backward of dF/d(out) = s2 (m values) times (1 - momentum) alpha, then
 * the eq 8 momentum step. */
static void train_step_at(Net *s, const double *s2, double rate, double momentum) {
    if (s->m == 1) {
        backward(s, s2[0] * ((1.0 - momentum) * rate));
    } else {
        for (Py_ssize_t k = 0; k < s->m; k++) s->s2[k] = s2[k];
        backward_m(s, (1.0 - momentum) * rate);
    }
    momentum_update(s, momentum);
}

/* Attribute `name` of obj as a double / an integer (the reference core's constants). */
static int attr_double(PyObject *obj, const char *name, double *out) {
    PyObject *v = PyObject_GetAttrString(obj, name);
    if (!v) return -1;
    *out = PyFloat_AsDouble(v);
    Py_DECREF(v);
    return (*out == -1.0 && PyErr_Occurred()) ? -1 : 0;
}

static int attr_ssize(PyObject *obj, const char *name, Py_ssize_t *out) {
    PyObject *v = PyObject_GetAttrString(obj, name);
    if (!v) return -1;
    *out = PyLong_AsSsize_t(v);
    Py_DECREF(v);
    return (*out == -1 && PyErr_Occurred()) ? -1 : 0;
}

static int attr_floats(PyObject *obj, const char *name, double *out, Py_ssize_t count) {
    PyObject *v = PyObject_GetAttrString(obj, name);
    if (!v) return -1;
    const int rc = floats_of(v, out, count, name);
    Py_DECREF(v);
    return rc;
}

/* The compiled Net of an MLP (its _net), a new reference, or NULL with a TypeError. */
static Net *net_of(PyObject *mlp) {
    PyObject *net = PyObject_GetAttrString(mlp, "_net");
    if (!net) return NULL;
    if (!PyObject_TypeCheck(net, &NetType)) {
        Py_DECREF(net);
        PyErr_SetString(PyExc_TypeError, "the network is not compiled (no Net)");
        return NULL;
    }
    return (Net *)net;
}

/* ---------------------------------------------------------------- ControllerCore */

enum { S_YO, S_YS, S_UO, S_US, S_RO, S_RS, S_LO, S_HI, N_SCALES };

typedef struct {
    PyObject_HEAD
    Net *net;
    Py_buffer xview;
    int have_x;
    double *x;
    Py_ssize_t n, r, ny, nu, nr, nx, u_at, r_at, updates, slow_count;
    double *scale[N_SCALES];
    double forget, slow_forget, consistency, floor_fraction;
    double rate_a0, rate_a1, rate_max, momentum, rate_delta, j_min;
    double dead_zone2, shrink, recover, min_factor;
    int normalised, gauss_newton, anti_windup, have_e_prev;
    double *mean, *abs_mean, *slow, *abs_slow, *sign, *floor, *e_prev, *clipped;
    double v_prev, learning_rate, lyapunov_dv, eq15_margin, stability_factor;
    Py_ssize_t stability_failures;
    double *mem;
} ControllerCore;

static void Core_dealloc(ControllerCore *self) {
    if (self->have_x) PyBuffer_Release(&self->xview);
    Py_XDECREF(self->net);
    PyMem_Free(self->mem);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int core_ready(ControllerCore *self) {
    if (self->mem) return 0;
    PyErr_SetString(PyExc_RuntimeError, "ControllerCore is not initialised");
    return -1;
}

/* ControllerCore(reference): the compiled twin of a controller_core.ControllerCore, taking
 * its constants, its network and its x buffer (its state starts as a new core's). */
static int Core_init(ControllerCore *self, PyObject *args, PyObject *kwds) {
    PyObject *ref, *mlp, *x;
    if (self->mem) {
        PyErr_SetString(PyExc_RuntimeError, "ControllerCore is already initialised");
        return -1;
    }
    if ((kwds && PyDict_Size(kwds) > 0) || !PyArg_ParseTuple(args, "O", &ref)) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "ControllerCore takes its reference core");
        return -1;
    }
    Py_ssize_t *ints[] = {&self->n, &self->r, &self->ny, &self->nu, &self->nr, &self->updates};
    const char *int_names[] = {"n", "r", "ny", "nu", "nr", "updates"};
    for (int i = 0; i < 6; i++)
        if (attr_ssize(ref, int_names[i], ints[i]) < 0) return -1;
    double *dbl[] = {&self->forget, &self->slow_forget, &self->consistency,
                     &self->floor_fraction, &self->rate_a0, &self->rate_a1, &self->rate_max,
                     &self->momentum, &self->rate_delta, &self->j_min, &self->dead_zone2,
                     &self->shrink, &self->recover, &self->min_factor};
    const char *dbl_names[] = {"forget", "slow_forget", "consistency", "floor_fraction",
                               "rate_a0", "rate_a1", "rate_max", "momentum", "rate_delta",
                               "j_min", "dead_zone2", "shrink", "recover", "min_factor"};
    for (int i = 0; i < 14; i++)
        if (attr_double(ref, dbl_names[i], dbl[i]) < 0) return -1;
    const char *flag_names[] = {"normalised", "gauss_newton", "anti_windup"};
    int *flags[] = {&self->normalised, &self->gauss_newton, &self->anti_windup};
    for (int i = 0; i < 3; i++) {
        PyObject *v = PyObject_GetAttrString(ref, flag_names[i]);
        if (!v) return -1;
        *flags[i] = PyObject_IsTrue(v);
        Py_DECREF(v);
        if (*flags[i] < 0) return -1;
    }
    const Py_ssize_t n = self->n, r = self->r;
    if (n < 1 || r < 1 || n > MAX_SIZE || r > MAX_SIZE) {
        PyErr_Format(PyExc_ValueError, "ControllerCore: n = %zd, r = %zd must be within 1..%d",
                     n, r, MAX_SIZE);
        return -1;
    }
    mlp = PyObject_GetAttrString(ref, "net");
    if (!mlp) return -1;
    self->net = net_of(mlp);
    Py_DECREF(mlp);
    if (!self->net) return -1;
    self->nx = n * (self->ny + self->nr) + r * self->nu;
    if (self->net->n != self->nx || self->net->m != r) {
        PyErr_Format(PyExc_ValueError, "ControllerCore: NNC has %zd inputs and %zd outputs, "
                     "expected %zd and %zd", self->net->n, self->net->m, self->nx, r);
        return -1;
    }
    self->u_at = n * self->ny;
    self->r_at = n * self->ny + r * self->nu;
    x = PyObject_GetAttrString(ref, "x");
    if (!x) return -1;
    const int got = get_doubles(x, &self->xview, PyBUF_WRITABLE, self->nx, "x");
    Py_DECREF(x);
    if (got < 0) return -1;
    self->have_x = 1;
    self->x = (double *)self->xview.buf;
    const Py_ssize_t nr_ = n * r;
    self->mem = PyMem_Calloc((size_t)(4 * n + 4 * r + 6 * nr_ + n + r), sizeof(double));
    if (!self->mem) {
        PyErr_NoMemory();
        return -1;
    }
    double *m = self->mem;
    const Py_ssize_t sizes[N_SCALES] = {n, n, r, r, n, n, r, r};
    const char *scale_names[N_SCALES] = {"y_offset", "y_scale", "u_offset", "u_scale",
                                         "r_offset", "r_scale", "u_min", "u_max"};
    for (int i = 0; i < N_SCALES; i++) {
        self->scale[i] = m;
        m += sizes[i];
        if (attr_floats(ref, scale_names[i], self->scale[i], sizes[i]) < 0) return -1;
    }
    double **lists[] = {&self->mean, &self->abs_mean, &self->slow, &self->abs_slow,
                        &self->sign, &self->floor};
    for (int i = 0; i < 6; i++) {
        *lists[i] = m;
        m += nr_;
    }
    for (Py_ssize_t i = 0; i < nr_; i++) self->sign[i] = 1.0;
    self->e_prev = m;
    m += n;
    self->clipped = m;
    self->stability_factor = 1.0;
    return 0;
}

/* J's running means (jacobian.JacobianSanity.track). */
static void core_track(ControllerCore *c, const double *J) {
    const Py_ssize_t count = c->n * c->r;
    const double f = c->forget;
    for (Py_ssize_t i = 0; i < count; i++) {
        c->mean[i] += f * (J[i] - c->mean[i]);
        c->abs_mean[i] += f * (fabs(J[i]) - c->abs_mean[i]);
    }
    int nonzero = 0;
    for (Py_ssize_t i = 0; i < count; i++) nonzero |= J[i] != 0.0;
    if (c->slow_forget > 0.0 && (c->slow_count || nonzero)) {
        c->slow_count += 1;
        const double fs = fmax(c->slow_forget, 1.0 / (double)c->slow_count);
        for (Py_ssize_t i = 0; i < count; i++) {
            c->slow[i] += fs * (J[i] - c->slow[i]);
            c->abs_slow[i] += fs * (fabs(J[i]) - c->abs_slow[i]);
        }
    }
}

/* J with its learned sign and at least the floor's magnitude (JacobianSanity.sane). */
static void core_sane(ControllerCore *c, const double *J, double *out) {
    for (Py_ssize_t i = 0; i < c->n * c->r; i++) {
        if (c->slow_forget > 0.0 && c->abs_slow[i] > 0.0) {
            const double sign = c->sign[i] = c->slow[i] >= 0.0 ? 1.0 : -1.0;
            out[i] = sign * fmax(sign * J[i], c->floor_fraction * c->abs_slow[i]);
        } else if (c->floor[i] <= 0.0) {
            out[i] = J[i];
        } else {
            if (c->mean[i] != 0.0) c->sign[i] = c->mean[i] > 0.0 ? 1.0 : -1.0;
            out[i] = c->sign[i] * fmax(c->sign[i] * J[i], c->floor[i]);
        }
    }
}

/* One learning step for eps and the sane J at the last forward pass (ControllerCore.step). */
static void core_step(ControllerCore *c, const double *e, const double *eps, const double *J,
                      const double *u_cause) {
    const Py_ssize_t n = c->n, r = c->r;
    double **sc = c->scale;
    int push[MAX_SIZE];
    for (Py_ssize_t j = 0; j < r; j++) push[j] = 0;
    if (c->anti_windup) {
        int all = 1;
        for (Py_ssize_t j = 0; j < r; j++) {
            const double cl = c->clipped[j];
            if (cl != 0.0) {
                double jt = J[j] * eps[0];
                for (Py_ssize_t i = 1; i < n; i++) jt += J[i * r + j] * eps[i];
                push[j] = cl * jt > 0.0;
            }
            all = all && push[j];
        }
        if (all) {
            c->learning_rate = 0.0;
            return;
        }
    }
    double worst = fabs(e[0]);
    for (Py_ssize_t i = 1; i < n; i++) worst = fmax(worst, fabs(e[i]));
    double rate = c->rate_a0 * exp(fmin(c->rate_a1 * worst, 50.0));
    if (c->gauss_newton || c->normalised) rate = fmin(rate, c->rate_max);
    c->learning_rate = rate * c->stability_factor;
    Net *net = c->net;
    if (c->gauss_newton) {
        double w[MAX_SIZE], du[MAX_SIZE], err[MAX_SIZE];
        for (Py_ssize_t i = 0; i < n; i++) w[i] = c->learning_rate * eps[i];
        if (!solve_floored(J, w, n, r, c->j_min, du)) return;
        for (Py_ssize_t j = 0; j < r; j++) {
            const double target = saturate(u_cause[j] + du[j], sc[S_LO][j], sc[S_HI][j]);
            err[j] = push[j] ? 0.0 : (target - sc[S_UO][j]) / sc[S_US][j] - net->out[j];
        }
        nlms(net, err, r, NULL, 1.0, c->rate_delta, c->momentum);
        return;
    }
    double eps_n[MAX_SIZE];
    for (Py_ssize_t i = 0; i < n; i++) eps_n[i] = eps[i] / sc[S_YS][i];
    if (c->normalised) {
        static double gain[MAX_SIZE * MAX_SIZE];
        for (Py_ssize_t i = 0; i < n; i++)
            for (Py_ssize_t j = 0; j < r; j++)
                gain[i * r + j] = push[j] ? 0.0 : J[i * r + j] * sc[S_US][j] / sc[S_YS][i];
        nlms(net, eps_n, n, gain, c->learning_rate, c->rate_delta, c->momentum);
        return;
    }
    double s2[MAX_SIZE];
    for (Py_ssize_t j = 0; j < r; j++) {
        double g = (-2.0 * eps_n[0]) * J[j];
        for (Py_ssize_t i = 1; i < n; i++) g += (-2.0 * eps_n[i]) * J[i * r + j];
        s2[j] = push[j] ? 0.0 : g * sc[S_US][j];
    }
    train_step_at(net, s2, c->learning_rate, c->momentum);
}

/* sense(y, r, yd, ym, J, terms, fresh, track) -> (e, inputs finite, J finite). */
static PyObject *Core_sense(ControllerCore *c, PyObject *const *args, Py_ssize_t nargs) {
    const Py_ssize_t n = c->n, nr_ = c->n * c->r;
    double y[MAX_SIZE], rr[MAX_SIZE], yd[MAX_SIZE], ym[MAX_SIZE], e[MAX_SIZE];
    static double J[MAX_SIZE * MAX_SIZE];
    if (core_ready(c) < 0 || check_nargs(nargs, 8, "sense") < 0) return NULL;
    const int have_ym = args[3] != Py_None, have_j = args[4] != Py_None;
    const int have_terms = args[5] != Py_None;
    const int fresh = PyObject_IsTrue(args[6]), track = PyObject_IsTrue(args[7]);
    if (fresh < 0 || track < 0) return NULL;
    if (floats_of(args[0], y, n, "sense: y") < 0 || floats_of(args[1], rr, n, "sense: r") < 0
        || floats_of(args[2], yd, n, "sense: yd") < 0
        || (have_ym && floats_of(args[3], ym, n, "sense: ym") < 0)
        || (have_j && floats_of(args[4], J, nr_, "sense: J") < 0))
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) e[i] = yd[i] - y[i];
    const double v = dot_from_first(e, e, n);
    if (fresh) c->v_prev = v;
    c->lyapunov_dv = v - c->v_prev;
    c->v_prev = v;
    c->eq15_margin = 0.0;
    if (have_ym && have_terms && c->have_e_prev) {
        double a[MAX_SIZE], b[MAX_SIZE], eps[MAX_SIZE];
        PyObject *terms = PySequence_Fast(args[5], "sense: terms");
        if (!terms) return NULL;
        if (PySequence_Fast_GET_SIZE(terms) != 2) {
            Py_DECREF(terms);
            PyErr_SetString(PyExc_ValueError, "sense: terms must be (A e, B e_prev)");
            return NULL;
        }
        const int bad = floats_of(PySequence_Fast_GET_ITEM(terms, 0), a, n, "sense: A e") < 0
                        || floats_of(PySequence_Fast_GET_ITEM(terms, 1), b, n,
                                     "sense: B e_prev") < 0;
        Py_DECREF(terms);
        if (bad) return NULL;
        for (Py_ssize_t i = 0; i < n; i++) eps[i] = ym[i] - y[i];
        const double lhs = dot_from_first(c->e_prev, c->e_prev, n) - dot_from_first(a, a, n);
        const double rhs = 2.0 * dot_from_first(eps, a, n) + 2.0 * dot_from_first(eps, b, n)
                           + 2.0 * dot_from_first(a, b, n) + dot_from_first(b, b, n)
                           + dot_from_first(eps, eps, n);
        c->eq15_margin = lhs - rhs;
    }
    memcpy(c->e_prev, e, (size_t)n * sizeof(double));
    c->have_e_prev = 1;
    const int inputs_ok = isfinite(v) && all_finite(rr, n);
    const int j_ok = !have_j || all_finite(J, nr_);
    if (track && inputs_ok && have_j && j_ok) core_track(c, J);
    PyObject *el = float_list(e, n);
    if (!el) return NULL;
    return Py_BuildValue("(NOO)", el, inputs_ok ? Py_True : Py_False, j_ok ? Py_True : Py_False);
}

/* learn(y, ym, e, J, u_cause, x_learn, stability): ControllerCore.learn. */
static PyObject *Core_learn(ControllerCore *c, PyObject *const *args, Py_ssize_t nargs) {
    const Py_ssize_t n = c->n, r = c->r, nr_ = c->n * c->r;
    double y[MAX_SIZE], ym[MAX_SIZE], e[MAX_SIZE], u_cause[MAX_SIZE], eps[MAX_SIZE];
    static double J[MAX_SIZE * MAX_SIZE], sane[MAX_SIZE * MAX_SIZE];
    Py_buffer xb;
    if (core_ready(c) < 0 || check_nargs(nargs, 7, "learn") < 0) return NULL;
    const int stability = PyObject_IsTrue(args[6]);
    if (stability < 0) return NULL;
    if (floats_of(args[0], y, n, "learn: y") < 0 || floats_of(args[1], ym, n, "learn: ym") < 0
        || floats_of(args[2], e, n, "learn: e") < 0
        || floats_of(args[3], J, nr_, "learn: J") < 0
        || floats_of(args[4], u_cause, r, "learn: u_cause") < 0)
        return NULL;
    if (get_doubles(args[5], &xb, 0, c->nx, "learn: x_learn") < 0) return NULL;
    if (stability) {
        double size2 = 0.0;
        for (Py_ssize_t i = 0; i < n; i++) {
            const double q = e[i] / c->scale[S_YS][i];
            size2 += q * q;
        }
        if (c->lyapunov_dv > 0.0 && size2 > c->dead_zone2) {
            c->stability_failures += 1;
            c->stability_factor = fmax(c->min_factor, c->stability_factor * c->shrink);
        } else {
            c->stability_factor += c->recover * (1.0 - c->stability_factor);
        }
    }
    for (Py_ssize_t i = 0; i < n; i++) eps[i] = ym[i] - y[i];
    if (all_finite(eps, n)) {
        core_sane(c, J, sane);
        for (Py_ssize_t i = 0; i < c->updates; i++) {
            if (i) forward_at(c->net, (const double *)xb.buf);
            core_step(c, e, eps, sane, u_cause);
        }
    }
    PyBuffer_Release(&xb);
    Py_RETURN_NONE;
}

/* act(y, r, u_prev, fresh) -> NNC's output at x_c(k), de-normalised (ControllerCore.act). */
static PyObject *Core_act(ControllerCore *c, PyObject *const *args, Py_ssize_t nargs) {
    const Py_ssize_t n = c->n, r = c->r, ny = c->ny, nu = c->nu, nrt = c->nr;
    double y[MAX_SIZE], rr[MAX_SIZE], u_prev[MAX_SIZE], out[MAX_SIZE];
    double **sc = c->scale, *x = c->x;
    if (core_ready(c) < 0 || check_nargs(nargs, 4, "act") < 0) return NULL;
    const int fresh = PyObject_IsTrue(args[3]);
    if (fresh < 0) return NULL;
    if (floats_of(args[0], y, n, "act: y") < 0 || floats_of(args[1], rr, n, "act: r") < 0
        || floats_of(args[2], u_prev, r, "act: u_prev") < 0)
        return NULL;
    if (fresh) {
        for (Py_ssize_t i = 0; i < n; i++) {
            const double yn = (y[i] - sc[S_YO][i]) / sc[S_YS][i];
            const double rn = (rr[i] - sc[S_RO][i]) / sc[S_RS][i];
            for (Py_ssize_t t = 0; t < ny; t++) x[i * ny + t] = yn;
            for (Py_ssize_t t = 0; t < nrt; t++) x[c->r_at + i * nrt + t] = rn;
        }
        for (Py_ssize_t j = 0; j < r; j++) {
            const double un = (u_prev[j] - sc[S_UO][j]) / sc[S_US][j];
            for (Py_ssize_t t = 0; t < nu; t++) x[c->u_at + j * nu + t] = un;
        }
    } else {
        memmove(x + 1, x, (size_t)(c->nx - 1) * sizeof(double));
        for (Py_ssize_t i = 0; i < n; i++) x[i * ny] = (y[i] - sc[S_YO][i]) / sc[S_YS][i];
        if (nu)
            for (Py_ssize_t j = 0; j < r; j++)
                x[c->u_at + j * nu] = (u_prev[j] - sc[S_UO][j]) / sc[S_US][j];
        if (nrt)
            for (Py_ssize_t i = 0; i < n; i++)
                x[c->r_at + i * nrt] = (rr[i] - sc[S_RO][i]) / sc[S_RS][i];
    }
    forward_at(c->net, x);
    for (Py_ssize_t j = 0; j < r; j++) out[j] = sc[S_UO][j] + sc[S_US][j] * c->net->out[j];
    return float_list(out, r);
}

/* finish(u, out, clip) -> u saturated; with clip, NNC's output's clip state first. */
static PyObject *Core_finish(ControllerCore *c, PyObject *const *args, Py_ssize_t nargs) {
    const Py_ssize_t r = c->r;
    double u[MAX_SIZE], out[MAX_SIZE];
    double **sc = c->scale;
    if (core_ready(c) < 0 || check_nargs(nargs, 3, "finish") < 0) return NULL;
    const int clip = PyObject_IsTrue(args[2]);
    if (clip < 0) return NULL;
    if (floats_of(args[0], u, r, "finish: u") < 0 || floats_of(args[1], out, r, "finish: out") < 0)
        return NULL;
    if (clip)
        for (Py_ssize_t j = 0; j < r; j++)
            c->clipped[j] = out[j] > sc[S_HI][j] ? 1.0 : (out[j] < sc[S_LO][j] ? -1.0 : 0.0);
    for (Py_ssize_t j = 0; j < r; j++) u[j] = saturate(u[j], sc[S_LO][j], sc[S_HI][j]);
    return float_list(u, r);
}

static PyObject *Core_track(ControllerCore *c, PyObject *arg) {
    static double J[MAX_SIZE * MAX_SIZE];
    if (core_ready(c) < 0 || floats_of(arg, J, c->n * c->r, "track: J") < 0) return NULL;
    core_track(c, J);
    Py_RETURN_NONE;
}

static PyObject *Core_sane(ControllerCore *c, PyObject *arg) {
    static double J[MAX_SIZE * MAX_SIZE], out[MAX_SIZE * MAX_SIZE];
    if (core_ready(c) < 0 || floats_of(arg, J, c->n * c->r, "sane: J") < 0) return NULL;
    core_sane(c, J, out);
    return float_list(out, c->n * c->r);
}

static PyObject *Core_consistent(ControllerCore *c, PyObject *Py_UNUSED(ignored)) {
    if (core_ready(c) < 0) return NULL;
    const Py_ssize_t count = c->n * c->r;
    const double size = norm_of(c->abs_mean, count);
    return PyBool_FromLong(size > 0.0 && norm_of(c->mean, count) >= c->consistency * size);
}

static PyObject *Core_switch_in(ControllerCore *c, PyObject *Py_UNUSED(ignored)) {
    if (core_ready(c) < 0) return NULL;
    for (Py_ssize_t i = 0; i < c->n * c->r; i++) {
        const double m = c->mean[i];
        if (m != 0.0) c->sign[i] = m > 0.0 ? 1.0 : -1.0;
        c->floor[i] = c->floor_fraction * fabs(m);
    }
    Py_RETURN_NONE;
}

/* The state as the reference core keeps it: lists of floats, scalars. */
#define CORE_LIST(name, field, count)                                                   \
    static PyObject *Core_get_##name(ControllerCore *c, void *Py_UNUSED(closure)) {     \
        if (core_ready(c) < 0) return NULL;                                              \
        return float_list(c->field, count);                                              \
    }
CORE_LIST(mean, mean, c->n * c->r)
CORE_LIST(abs_mean, abs_mean, c->n * c->r)
CORE_LIST(slow, slow, c->n * c->r)
CORE_LIST(abs_slow, abs_slow, c->n * c->r)
CORE_LIST(sign, sign, c->n * c->r)
CORE_LIST(floor, floor, c->n * c->r)
CORE_LIST(clipped, clipped, c->r)

static int Core_set_clipped(ControllerCore *c, PyObject *value, void *Py_UNUSED(closure)) {
    if (!value) {
        PyErr_SetString(PyExc_AttributeError, "clipped cannot be deleted");
        return -1;
    }
    return core_ready(c) < 0 ? -1 : floats_of(value, c->clipped, c->r, "clipped");
}

static PyObject *Core_get_e_prev(ControllerCore *c, void *Py_UNUSED(closure)) {
    if (core_ready(c) < 0) return NULL;
    if (!c->have_e_prev) Py_RETURN_NONE;
    return float_list(c->e_prev, c->n);
}

#define CORE_DOUBLE(name)                                                               \
    static PyObject *Core_get_##name(ControllerCore *c, void *Py_UNUSED(closure)) {     \
        return PyFloat_FromDouble(c->name);                                              \
    }
CORE_DOUBLE(v_prev)
CORE_DOUBLE(learning_rate)
CORE_DOUBLE(lyapunov_dv)
CORE_DOUBLE(eq15_margin)
CORE_DOUBLE(stability_factor)

static PyObject *Core_get_stability_failures(ControllerCore *c, void *Py_UNUSED(closure)) {
    return PyLong_FromSsize_t(c->stability_failures);
}

static PyGetSetDef Core_getset[] = {
    {"mean", (getter)Core_get_mean, NULL, "running mean of J", NULL},
    {"abs_mean", (getter)Core_get_abs_mean, NULL, "running mean of |J|", NULL},
    {"slow", (getter)Core_get_slow, NULL, "slow running mean of J", NULL},
    {"abs_slow", (getter)Core_get_abs_slow, NULL, "slow running mean of |J|", NULL},
    {"sign", (getter)Core_get_sign, NULL, "J's learned sign, entry by entry", NULL},
    {"floor", (getter)Core_get_floor, NULL, "J's floor, entry by entry", NULL},
    {"clipped", (getter)Core_get_clipped, (setter)Core_set_clipped,
     "+1 / -1: NNC's output at k-1 above u_max / below u_min", NULL},
    {"e_prev", (getter)Core_get_e_prev, NULL, "e(k-1), for eq 15 (None before sample 1)", NULL},
    {"v_prev", (getter)Core_get_v_prev, NULL, "V(k-1) of eq 13", NULL},
    {"learning_rate", (getter)Core_get_learning_rate, NULL, "alpha_c of the last step", NULL},
    {"lyapunov_dv", (getter)Core_get_lyapunov_dv, NULL, "V(k) - V(k-1)", NULL},
    {"eq15_margin", (getter)Core_get_eq15_margin, NULL, "eq 15's margin", NULL},
    {"stability_factor", (getter)Core_get_stability_factor, NULL, "the rate factor", NULL},
    {"stability_failures", (getter)Core_get_stability_failures, NULL, "its shrinks", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

/* Set the doubles of a retune from a fastcall argument vector (``names`` says what each is). */
static int retune_doubles(PyObject *const *args, Py_ssize_t nargs, double **out,
                          Py_ssize_t count, const char *usage) {
    if (nargs != count) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd numbers, got %zd", usage, count, nargs);
        return -1;
    }
    double v[8];
    for (Py_ssize_t i = 0; i < count; i++) {
        v[i] = PyFloat_AsDouble(args[i]);
        if (v[i] == -1.0 && PyErr_Occurred()) return -1;
    }
    for (Py_ssize_t i = 0; i < count; i++) *out[i] = v[i];
    return 0;
}

/* retune(rate_a0, rate_a1, rate_max, momentum): controller_core.ControllerCore.retune. */
static PyObject *Core_retune(ControllerCore *c, PyObject *const *args, Py_ssize_t nargs) {
    if (core_ready(c) < 0) return NULL;
    double *out[] = {&c->rate_a0, &c->rate_a1, &c->rate_max, &c->momentum};
    if (retune_doubles(args, nargs, out, 4, "retune(rate_a0, rate_a1, rate_max, momentum)") < 0)
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef Core_methods[] = {
    {"sense", (PyCFunction)(void (*)(void))Core_sense, METH_FASTCALL,
     "sense(y, r, yd, ym, J, terms, fresh, track) -> (e, inputs finite, J finite)."},
    {"learn", (PyCFunction)(void (*)(void))Core_learn, METH_FASTCALL,
     "learn(y, ym, e, J, u_cause, x_learn, stability): the sample's learning steps."},
    {"act", (PyCFunction)(void (*)(void))Core_act, METH_FASTCALL,
     "act(y, r, u_prev, fresh) -> NNC's output at x_c(k), de-normalised."},
    {"finish", (PyCFunction)(void (*)(void))Core_finish, METH_FASTCALL,
     "finish(u, out, clip) -> u saturated (clip: NNC's clip state first)."},
    {"track", (PyCFunction)Core_track, METH_O, "track(J): J's running means."},
    {"sane", (PyCFunction)Core_sane, METH_O, "sane(J) -> J with its sign and floor."},
    {"consistent", (PyCFunction)Core_consistent, METH_NOARGS, "consistent() -> J is sane."},
    {"switch_in", (PyCFunction)Core_switch_in, METH_NOARGS, "switch_in(): sign and floor."},
    {"retune", (PyCFunction)(void (*)(void))Core_retune, METH_FASTCALL,
     "retune(rate_a0, rate_a1, rate_max, momentum): eq 8's rate and momentum from now on."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "neuro_mrac.core._mlp_kernel.ControllerCore",
    .tp_basicsize = sizeof(ControllerCore),
    .tp_dealloc = (destructor)Core_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The controller's per-sample arithmetic (controller_core.ControllerCore).",
    .tp_methods = Core_methods,
    .tp_getset = Core_getset,
    .tp_init = (initproc)Core_init,
    .tp_new = PyType_GenericNew,
};


/* ---------------------------------------------------------------- IdentifierCore */

typedef struct {
    PyObject_HEAD
    Net **nets;
    Py_buffer *healthy;
    Py_ssize_t count, held_healthy;
    Py_buffer xview, inview;
    int have_x, have_in;
    double *x, *input;
    Py_ssize_t n, r, ny, nu, nx;
    Py_ssize_t y_slots[MAX_SIZE], u_slots[MAX_SIZE];
    double y_off[MAX_SIZE], y_sc[MAX_SIZE], u_off[MAX_SIZE], u_sc[MAX_SIZE];
    double out_scale[MAX_SIZE], last_error[MAX_SIZE];
    int increment[MAX_SIZE];
    double learning_rate, momentum, rate_delta;
    int normalised, ready, have_payload;
    Py_buffer payload;           /* the weights payload, its blocks (per network) and x's */
    Py_ssize_t *blocks, x_at;
    double *ratios;
} IdentifierCore;

static void Ident_dealloc(IdentifierCore *self) {
    for (Py_ssize_t i = 0; i < self->held_healthy; i++) PyBuffer_Release(&self->healthy[i]);
    for (Py_ssize_t i = 0; i < self->count; i++) Py_XDECREF(self->nets ? self->nets[i] : NULL);
    PyMem_Free(self->nets);
    PyMem_Free(self->healthy);
    if (self->have_x) PyBuffer_Release(&self->xview);
    if (self->have_in) PyBuffer_Release(&self->inview);
    if (self->have_payload) PyBuffer_Release(&self->payload);
    PyMem_Free(self->blocks);
    PyMem_Free(self->ratios);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int ident_ready(IdentifierCore *self) {
    if (self->ready) return 0;
    PyErr_SetString(PyExc_RuntimeError, "IdentifierCore is not initialised");
    return -1;
}

static int attr_slots(PyObject *obj, const char *name, Py_ssize_t *out, Py_ssize_t count,
                      Py_ssize_t bound) {
    PyObject *v = PyObject_GetAttrString(obj, name);
    if (!v) return -1;
    const Py_ssize_t got = index_sequence(v, out, MAX_SIZE, bound, name);
    Py_DECREF(v);
    if (got < 0) return -1;
    if (got != count) {
        PyErr_Format(PyExc_ValueError, "%s has %zd entries, expected %zd", name, got, count);
        return -1;
    }
    return 0;
}

/* IdentifierCore(reference): the compiled twin of an identifier_core.IdentifierCore, with
 * its constants, networks, healthy snapshots and buffers. */
static int Ident_init(IdentifierCore *self, PyObject *args, PyObject *kwds) {
    PyObject *ref;
    if (self->ready || self->nets) {
        PyErr_SetString(PyExc_RuntimeError, "IdentifierCore is already initialised");
        return -1;
    }
    if ((kwds && PyDict_Size(kwds) > 0) || !PyArg_ParseTuple(args, "O", &ref)) {
        if (!PyErr_Occurred())
            PyErr_SetString(PyExc_TypeError, "IdentifierCore takes its reference core");
        return -1;
    }
    Py_ssize_t *ints[] = {&self->n, &self->r, &self->ny, &self->nu, &self->nx};
    const char *int_names[] = {"n", "r", "ny", "nu", "nx"};
    for (int i = 0; i < 5; i++)
        if (attr_ssize(ref, int_names[i], ints[i]) < 0) return -1;
    const Py_ssize_t n = self->n, r = self->r;
    if (n < 1 || r < 1 || n > MAX_SIZE || r > MAX_SIZE || self->nx < 1) {
        PyErr_Format(PyExc_ValueError, "IdentifierCore: n = %zd, r = %zd must be within 1..%d",
                     n, r, MAX_SIZE);
        return -1;
    }
    if (attr_slots(ref, "y_slots", self->y_slots, n, self->nx) < 0
        || attr_slots(ref, "u_slots", self->u_slots, r, self->nx) < 0
        || attr_floats(ref, "y_offset", self->y_off, n) < 0
        || attr_floats(ref, "y_scale", self->y_sc, n) < 0
        || attr_floats(ref, "u_offset", self->u_off, r) < 0
        || attr_floats(ref, "u_scale", self->u_sc, r) < 0
        || attr_floats(ref, "out_scale", self->out_scale, n) < 0
        || attr_double(ref, "learning_rate", &self->learning_rate) < 0
        || attr_double(ref, "momentum", &self->momentum) < 0
        || attr_double(ref, "rate_delta", &self->rate_delta) < 0)
        return -1;
    const char *flag_names[] = {"normalised"};
    PyObject *v = PyObject_GetAttrString(ref, flag_names[0]);
    if (!v) return -1;
    self->normalised = PyObject_IsTrue(v);
    Py_DECREF(v);
    if (self->normalised < 0) return -1;
    PyObject *inc = PyObject_GetAttrString(ref, "increment");
    if (!inc) return -1;
    PyObject *incs = PySequence_Fast(inc, "increment");
    Py_DECREF(inc);
    if (!incs) return -1;
    if (PySequence_Fast_GET_SIZE(incs) != n) {
        Py_DECREF(incs);
        PyErr_SetString(PyExc_ValueError, "increment must have one flag per output");
        return -1;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        self->increment[i] = PyObject_IsTrue(PySequence_Fast_GET_ITEM(incs, i));
        if (self->increment[i] < 0) {
            Py_DECREF(incs);
            return -1;
        }
    }
    Py_DECREF(incs);
    PyObject *x = PyObject_GetAttrString(ref, "x");
    if (!x) return -1;
    int got = get_doubles(x, &self->xview, PyBUF_WRITABLE, self->nx, "x");
    Py_DECREF(x);
    if (got < 0) return -1;
    self->have_x = 1;
    self->x = (double *)self->xview.buf;
    PyObject *in = PyObject_GetAttrString(ref, "input");
    if (!in) return -1;
    got = get_doubles(in, &self->inview, PyBUF_WRITABLE, self->nx, "input");
    Py_DECREF(in);
    if (got < 0) return -1;
    self->have_in = 1;
    self->input = (double *)self->inview.buf;
    PyObject *nets = PyObject_GetAttrString(ref, "nets");
    if (!nets) return -1;
    PyObject *seq = PySequence_Fast(nets, "nets");
    Py_DECREF(nets);
    if (!seq) return -1;
    const Py_ssize_t count = PySequence_Fast_GET_SIZE(seq);
    self->nets = PyMem_Calloc((size_t)(count ? count : 1), sizeof(Net *));
    self->healthy = PyMem_Calloc((size_t)(count ? count : 1), sizeof(Py_buffer));
    if (!self->nets || !self->healthy) {
        Py_DECREF(seq);
        PyErr_NoMemory();
        return -1;
    }
    Py_ssize_t outputs = 0;
    for (Py_ssize_t i = 0; i < count; i++) {
        Net *net = net_of(PySequence_Fast_GET_ITEM(seq, i));
        if (!net) {
            Py_DECREF(seq);
            return -1;
        }
        self->nets[i] = net;
        self->count = i + 1;
        if (net->n != self->nx || net->xa != self->input) {
            Py_DECREF(seq);
            PyErr_SetString(PyExc_ValueError, "IdentifierCore: every network must read the "
                                              "identifier's one input buffer");
            return -1;
        }
        outputs += net->m;
    }
    Py_DECREF(seq);
    if (outputs != n) {
        PyErr_Format(PyExc_ValueError, "IdentifierCore: the networks have %zd outputs, "
                     "expected %zd", outputs, n);
        return -1;
    }
    PyObject *healthy = PyObject_GetAttrString(ref, "healthy");
    if (!healthy) return -1;
    seq = PySequence_Fast(healthy, "healthy");
    Py_DECREF(healthy);
    if (!seq) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != count) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "IdentifierCore: one healthy snapshot per network");
        return -1;
    }
    for (Py_ssize_t i = 0; i < count; i++) {
        if (get_doubles(PySequence_Fast_GET_ITEM(seq, i), &self->healthy[i], PyBUF_WRITABLE,
                        self->nets[i]->size, "healthy") < 0) {
            Py_DECREF(seq);
            return -1;
        }
        self->held_healthy = i + 1;
    }
    Py_DECREF(seq);
    /* the payload: its buffer, x's offset, and one block (5 offsets, the ratios) per network */
    PyObject *payload = PyObject_GetAttrString(ref, "payload");
    if (!payload) return -1;
    got = PyObject_GetBuffer(payload, &self->payload,
                             PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT);
    Py_DECREF(payload);
    if (got < 0) return -1;
    self->have_payload = 1;
    if (self->payload.itemsize != 8 || strcmp(self->payload.format, "d") != 0) {
        PyErr_SetString(PyExc_ValueError, "IdentifierCore: the payload must be float64");
        return -1;
    }
    if (attr_ssize(ref, "x_at", &self->x_at) < 0) return -1;
    if (self->x_at < 0 || self->x_at + self->nx > self->payload.len / 8) {
        PyErr_SetString(PyExc_ValueError, "IdentifierCore: x does not fit the payload");
        return -1;
    }
    self->blocks = PyMem_Calloc((size_t)(5 * count + 1), sizeof(Py_ssize_t));
    self->ratios = PyMem_Calloc((size_t)(n + 1), sizeof(double));
    if (!self->blocks || !self->ratios) {
        PyErr_NoMemory();
        return -1;
    }
    PyObject *blocks = PyObject_GetAttrString(ref, "blocks");
    if (!blocks) return -1;
    seq = PySequence_Fast(blocks, "blocks");
    Py_DECREF(blocks);
    if (!seq) return -1;
    if (PySequence_Fast_GET_SIZE(seq) != count) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "IdentifierCore: one payload block per network");
        return -1;
    }
    Py_ssize_t row = 0;
    for (Py_ssize_t k = 0; k < count; k++) {
        PyObject *block = PySequence_Fast(PySequence_Fast_GET_ITEM(seq, k), "block");
        if (!block || PySequence_Fast_GET_SIZE(block) != 6
            || ssize_args(PySequence_Fast_ITEMS(block), 5, self->blocks + 5 * k) < 0
            || block_ratios(PySequence_Fast_GET_ITEM(block, 5), self->nets[k]->m,
                            self->ratios + row) < 0) {
            if (block && !PyErr_Occurred())
                PyErr_SetString(PyExc_ValueError, "a block is 5 offsets and the ratios");
            Py_XDECREF(block);
            Py_DECREF(seq);
            return -1;
        }
        Py_DECREF(block);
        row += self->nets[k]->m;
    }
    Py_DECREF(seq);
    for (Py_ssize_t i = 0; i < n; i++) self->last_error[i] = NAN;
    self->ready = 1;
    return 0;
}

/* y_hat of the networks at the regressor xs (copied into their input unless it is it). */
static void ident_predict(IdentifierCore *c, const double *xs, double *y_hat) {
    double out[MAX_SIZE];
    if (xs != c->input) memcpy(c->input, xs, (size_t)c->nx * sizeof(double));
    Py_ssize_t i = 0;
    for (Py_ssize_t k = 0; k < c->count; k++) {
        Net *net = c->nets[k];
        if (net->m == 1) {
            out[i++] = forward(net);
        } else {
            forward_m(net);
            for (Py_ssize_t j = 0; j < net->m; j++) out[i++] = net->out[j];
        }
    }
    for (i = 0; i < c->n; i++)
        y_hat[i] = c->increment[i]
            ? c->y_off[i] + c->y_sc[i] * xs[c->y_slots[i]] + c->out_scale[i] * out[i]
            : c->y_off[i] + c->y_sc[i] * out[i];
}

/* One eq 8 step of every network on its normalised errors (IdentifierCore.learn). */
static void ident_learn(IdentifierCore *c, const double *err) {
    Py_ssize_t i = 0;
    for (Py_ssize_t k = 0; k < c->count; k++) {
        Net *net = c->nets[k];
        if (c->normalised) {
            nlms(net, err + i, net->m, NULL, c->learning_rate, c->rate_delta, c->momentum);
        } else {
            double s2[MAX_SIZE];
            for (Py_ssize_t j = 0; j < net->m; j++) s2[j] = -2.0 * err[i + j];
            train_step_at(net, s2, c->learning_rate, c->momentum);
        }
        i += net->m;
    }
}

static PyObject *Ident_complete(IdentifierCore *c, PyObject *arg) {
    double u[MAX_SIZE];
    if (ident_ready(c) < 0 || floats_of(arg, u, c->r, "complete: u") < 0) return NULL;
    for (Py_ssize_t j = 0; j < c->r; j++) c->x[c->u_slots[j]] = (u[j] - c->u_off[j]) / c->u_sc[j];
    Py_RETURN_NONE;
}

static PyObject *Ident_predict(IdentifierCore *c, PyObject *arg) {
    Py_buffer xb;
    double y_hat[MAX_SIZE];
    if (ident_ready(c) < 0 || get_doubles(arg, &xb, 0, c->nx, "predict: x") < 0) return NULL;
    ident_predict(c, (const double *)xb.buf, y_hat);
    PyBuffer_Release(&xb);
    return float_list(y_hat, c->n);
}

static PyObject *Ident_learn(IdentifierCore *c, PyObject *arg) {
    double err[MAX_SIZE];
    if (ident_ready(c) < 0 || floats_of(arg, err, c->n, "learn: err") < 0) return NULL;
    ident_learn(c, err);
    Py_RETURN_NONE;
}

/* score(y, scored, learning, limit2, snapshot) -> (y_hat, verdict, |w|^2). */
static PyObject *Ident_score(IdentifierCore *c, PyObject *const *args, Py_ssize_t nargs) {
    const Py_ssize_t n = c->n;
    double y[MAX_SIZE], y_hat[MAX_SIZE], err[MAX_SIZE];
    Py_buffer xb;
    if (ident_ready(c) < 0 || check_nargs(nargs, 5, "score") < 0) return NULL;
    const int have = args[1] != Py_None;
    const int learning = PyObject_IsTrue(args[2]), snapshot = PyObject_IsTrue(args[4]);
    const double limit2 = PyFloat_AsDouble(args[3]);
    if (learning < 0 || snapshot < 0 || (limit2 == -1.0 && PyErr_Occurred())) return NULL;
    if (floats_of(args[0], y, n, "score: y") < 0) return NULL;
    if (have) {
        if (get_doubles(args[1], &xb, 0, c->nx, "score: scored") < 0) return NULL;
        ident_predict(c, (const double *)xb.buf, y_hat);
        PyBuffer_Release(&xb);
    } else {
        for (Py_ssize_t i = 0; i < n; i++) y_hat[i] = NAN;
    }
    for (Py_ssize_t i = 0; i < n; i++) {
        err[i] = (y[i] - y_hat[i]) / c->out_scale[i];
        c->last_error[i] = y[i] - y_hat[i];
    }
    int verdict = 0;
    double norm2 = 0.0;
    if (have && learning) {
        if (!all_finite(y_hat, n)) {
            verdict = 1;
        } else {
            if (limit2 >= 0.0) {
                for (Py_ssize_t k = 0; k < c->count; k++)
                    for (Py_ssize_t i = 0; i < c->nets[k]->size; i++)
                        norm2 += c->nets[k]->p[i] * c->nets[k]->p[i];
                if (!(norm2 <= limit2)) verdict = 2;
            }
            if (!verdict) {
                if (snapshot)
                    for (Py_ssize_t k = 0; k < c->count; k++)
                        memcpy(c->healthy[k].buf, c->nets[k]->p,
                               (size_t)c->nets[k]->size * sizeof(double));
                if (all_finite(err, n)) ident_learn(c, err);
            }
        }
    }
    PyObject *yl = float_list(y_hat, n);
    if (!yl) return NULL;
    return Py_BuildValue("(Nid)", yl, verdict, norm2);
}

static PyObject *Ident_advance(IdentifierCore *c, PyObject *arg) {
    double y[MAX_SIZE];
    if (ident_ready(c) < 0 || floats_of(arg, y, c->n, "advance: y") < 0) return NULL;
    double *x = c->x;
    memmove(x + 1, x, (size_t)(c->nx - 1) * sizeof(double));
    for (Py_ssize_t i = 0; i < c->n; i++) x[c->y_slots[i]] = (y[i] - c->y_off[i]) / c->y_sc[i];
    for (Py_ssize_t j = 0; j < c->r; j++) x[c->u_slots[j]] = 0.0;
    Py_RETURN_NONE;
}

/* write_payload() -> the payload: every network's block, then x(k) (IdentifierCore's). */
static PyObject *Ident_write_payload(IdentifierCore *c, PyObject *Py_UNUSED(ignored)) {
    if (ident_ready(c) < 0) return NULL;
    double *o = (double *)c->payload.buf;
    const Py_ssize_t len = c->payload.len / 8;
    Py_ssize_t row = 0;
    for (Py_ssize_t k = 0; k < c->count; k++) {
        if (write_block_into(c->nets[k], o, len, c->blocks + 5 * k, c->ratios + row) < 0)
            return NULL;
        row += c->nets[k]->m;
    }
    memcpy(o + c->x_at, c->x, (size_t)c->nx * sizeof(double));
    Py_INCREF(c->payload.obj);
    return c->payload.obj;
}

static PyObject *Ident_get_last_error(IdentifierCore *c, void *Py_UNUSED(closure)) {
    if (ident_ready(c) < 0) return NULL;
    return float_list(c->last_error, c->n);
}

static PyGetSetDef Ident_getset[] = {
    {"last_error", (getter)Ident_get_last_error, NULL, "y(k) - y_hat(k) last scored", NULL},
    {NULL, NULL, NULL, NULL, NULL}};

/* retune(learning_rate, momentum): identifier_core.IdentifierCore.retune. */
static PyObject *Ident_retune(IdentifierCore *c, PyObject *const *args, Py_ssize_t nargs) {
    if (ident_ready(c) < 0) return NULL;
    double *out[] = {&c->learning_rate, &c->momentum};
    if (retune_doubles(args, nargs, out, 2, "retune(learning_rate, momentum)") < 0)
        return NULL;
    Py_RETURN_NONE;
}

static PyMethodDef Ident_methods[] = {
    {"complete", (PyCFunction)Ident_complete, METH_O, "complete(u): u(k-1) into x."},
    {"predict", (PyCFunction)Ident_predict, METH_O, "predict(x) -> y_hat."},
    {"learn", (PyCFunction)Ident_learn, METH_O, "learn(err): every network's eq 8 step."},
    {"score", (PyCFunction)(void (*)(void))Ident_score, METH_FASTCALL,
     "score(y, scored, learning, limit2, snapshot) -> (y_hat, verdict, |w|^2)."},
    {"advance", (PyCFunction)Ident_advance, METH_O, "advance(y): x(k) from x(k-1)."},
    {"retune", (PyCFunction)(void (*)(void))Ident_retune, METH_FASTCALL,
     "retune(learning_rate, momentum): eq 8's rate and momentum from now on."},
    {"write_payload", (PyCFunction)Ident_write_payload, METH_NOARGS,
     "write_payload() -> the weights payload, written: W(k) and x(k)."},
    {NULL, NULL, 0, NULL}};

static PyTypeObject IdentType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "neuro_mrac.core._mlp_kernel.IdentifierCore",
    .tp_basicsize = sizeof(IdentifierCore),
    .tp_dealloc = (destructor)Ident_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The identifier's per-sample arithmetic (identifier_core.IdentifierCore).",
    .tp_methods = Ident_methods,
    .tp_getset = Ident_getset,
    .tp_init = (initproc)Ident_init,
    .tp_new = PyType_GenericNew,
};

/* augmented_step(A, B, y, yd, yd_next, e_prev) -> (ym, A e, B e_prev, e): eq 4,
 * ym(k+1) = yd(k+1) - A e(k) - B e(k-1), e = yd - y, A and B n x n row-major
 * (augmented.augmented_step, value for value). */
static PyObject *augmented_step(PyObject *Py_UNUSED(mod), PyObject *const *args,
                                Py_ssize_t nargs) {
    static double A[MAX_SIZE * MAX_SIZE], B[MAX_SIZE * MAX_SIZE];
    double y[MAX_SIZE], yd[MAX_SIZE], yd_next[MAX_SIZE], e_prev[MAX_SIZE], e[MAX_SIZE];
    double a_e[MAX_SIZE], b_e[MAX_SIZE], ym[MAX_SIZE];
    if (check_nargs(nargs, 6, "augmented_step") < 0) return NULL;
    const Py_ssize_t n = float_sequence(args[2], y, -1, MAX_SIZE, "augmented_step: y");
    if (n < 0) return NULL;
    if (float_sequence(args[0], A, n * n, n * n, "augmented_step: A") < 0
        || float_sequence(args[1], B, n * n, n * n, "augmented_step: B") < 0
        || float_sequence(args[3], yd, n, n, "augmented_step: yd") < 0
        || float_sequence(args[4], yd_next, n, n, "augmented_step: yd_next") < 0
        || float_sequence(args[5], e_prev, n, n, "augmented_step: e_prev") < 0)
        return NULL;
    for (Py_ssize_t i = 0; i < n; i++) e[i] = yd[i] - y[i];
    for (Py_ssize_t i = 0; i < n; i++) {
        a_e[i] = dot_from_first(A + i * n, e, n);
        b_e[i] = dot_from_first(B + i * n, e_prev, n);
        ym[i] = yd_next[i] - a_e[i] - b_e[i];
    }
    return Py_BuildValue("(NNNN)", float_list(ym, n), float_list(a_e, n), float_list(b_e, n),
                         float_list(e, n));
}

/* all_finite(values) -> every value of the sequence finite. */
static PyObject *all_finite_of(PyObject *Py_UNUSED(mod), PyObject *arg) {
    PyObject *seq = PySequence_Fast(arg, "all_finite: values");
    if (!seq) return NULL;
    PyObject **items = PySequence_Fast_ITEMS(seq);
    int ok = 1;
    for (Py_ssize_t i = 0; i < PySequence_Fast_GET_SIZE(seq) && ok; i++) {
        const double v = PyFloat_AsDouble(items[i]);
        if (v == -1.0 && PyErr_Occurred()) {
            Py_DECREF(seq);
            return NULL;
        }
        ok = isfinite(v);
    }
    Py_DECREF(seq);
    return PyBool_FromLong(ok);
}

static PyMethodDef module_methods[] = {
    {"all_finite", (PyCFunction)all_finite_of, METH_O, "all_finite(values) -> bool."},
    {"payload_sensitivity", (PyCFunction)(void (*)(void))payload_sensitivity, METH_FASTCALL,
     "payload_sensitivity(payload, h, nx, n, slots, u, u_offset, u_scale, y_scale, x) -> "
     "(jac, pred): dy_hat/du (n x r, row-major) and the normalised prediction of an "
     "identifier weights payload."},
    {"augmented_step", (PyCFunction)(void (*)(void))augmented_step, METH_FASTCALL,
     "augmented_step(A, B, y, yd, yd_next, e_prev) -> (ym, A e, B e_prev, e): eq 4."},
    {"floored_solve", (PyCFunction)(void (*)(void))floored_solve, METH_FASTCALL,
     "floored_solve(J, w, n, r, floor) -> x (a list) or None: J^+ w, J's singular values "
     "floored."},
    {NULL, NULL, 0, NULL}};

static struct PyModuleDef moduledef = {
    PyModuleDef_HEAD_INIT, "_mlp_kernel",
    "Compiled per-sample steps of MLPs (see neuro_mrac.core.mlp).", -1,
    module_methods};

PyMODINIT_FUNC PyInit__mlp_kernel(void) {
    if (PyType_Ready(&NetType) < 0 || PyType_Ready(&CoreType) < 0
        || PyType_Ready(&IdentType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&moduledef);
    if (!m) return NULL;
    Py_INCREF(&NetType);
    if (PyModule_AddObject(m, "Net", (PyObject *)&NetType) < 0) {
        Py_DECREF(&NetType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&CoreType);
    if (PyModule_AddObject(m, "ControllerCore", (PyObject *)&CoreType) < 0) {
        Py_DECREF(&CoreType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&IdentType);
    if (PyModule_AddObject(m, "IdentifierCore", (PyObject *)&IdentType) < 0) {
        Py_DECREF(&IdentType);
        Py_DECREF(m);
        return NULL;
    }
    if (PyModule_AddStringConstant(m, "SOURCE_SHA256", NEURO_MRAC_KERNEL_SOURCE_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
