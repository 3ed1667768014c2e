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

/* write_block(payload, w1_at, b1_at, w2_at, w2_stride, b2_at, ratios): this network's W1 (h
 * rows of n), b1, W2 (m rows of h, row k at w2_at + k w2_stride, times ratios[k]) and b2
 * (times ratios[k]) into a weights payload at those offsets (an identifier's block of the
 * wire's W1, b1, W2, b2; ratios a float for every row, or m of them). */
static PyObject *Net_write_block(Net *self, PyObject *const *args, Py_ssize_t nargs) {
    Py_buffer b;
    Py_ssize_t at[5];
    double ratios[NLMS_MAX_ERRORS];
    if (check_ready(self) < 0) return NULL;
    if (check_nargs(nargs, 7, "write_block") < 0) return NULL;
    if (ssize_args(args + 1, 5, at) < 0) return NULL;
    const Py_ssize_t n = self->n, h = self->h, m = self->m, n1 = n + 1;
    if (m > NLMS_MAX_ERRORS) {
        PyErr_Format(PyExc_ValueError, "write_block: at most %d outputs", NLMS_MAX_ERRORS);
        return NULL;
    }
    if (PyFloat_Check(args[6])) {
        for (Py_ssize_t k = 0; k < m; k++) ratios[k] = PyFloat_AS_DOUBLE(args[6]);
    } else if (float_sequence(args[6], ratios, m, m, "write_block: ratios") < 0) {
        return NULL;
    }
    if (PyObject_GetBuffer(args[0], &b, PyBUF_C_CONTIGUOUS | PyBUF_WRITABLE | PyBUF_FORMAT) < 0)
        return NULL;
    const Py_ssize_t len = b.len / 8, w1_at = at[0], b1_at = at[1], w2_at = at[2],
                     w2_stride = at[3], b2_at = at[4];
    if (b.itemsize != 8 || !b.format || strcmp(b.format, "d") != 0 || w1_at < 0 || b1_at < 0
        || w2_at < 0 || w2_stride < h || b2_at < 0 || w1_at + h * n > len || b1_at + h > len
        || w2_at + (m - 1) * w2_stride + h > len || b2_at + m > len) {
        PyBuffer_Release(&b);
        PyErr_SetString(PyExc_ValueError, "write_block: the offsets do not fit the payload "
                                          "(contiguous float64)");
        return NULL;
    }
    double *o = (double *)b.buf;
    const double *p = self->p, *l2 = p + h * n1;
    for (Py_ssize_t i = 0; i < h; i++) {
        for (Py_ssize_t c = 0; c < n; c++) o[w1_at + i * n + c] = p[i * n1 + c];
        o[b1_at + i] = p[i * n1 + n];
    }
    for (Py_ssize_t k = 0; k < m; k++) {
        for (Py_ssize_t i = 0; i < h; i++)
            o[w2_at + k * w2_stride + i] = l2[k * (h + 1) + i] * ratios[k];
        o[b2_at + k] = l2[k * (h + 1) + h] * ratios[k];
    }
    PyBuffer_Release(&b);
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

/* A new tuple of the count doubles at v, or NULL. */
static PyObject *float_tuple(const double *v, Py_ssize_t count) {
    PyObject *t = PyTuple_New(count);
    if (!t) return NULL;
    for (Py_ssize_t i = 0; i < count; i++) {
        PyObject *f = PyFloat_FromDouble(v[i]);
        if (!f) {
            Py_DECREF(t);
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

/* payload_sensitivity(payload, h, nx, n, slots, u_n, x) -> (jac, pred): the identifier
 * network of a weights payload (W1 (h x nx), b1, W2 (n x h), b2, x (nx), then anything)
 * at its regressor with entry slots[c] set to u_n[c] (section 2.6), for n outputs and
 * r = len(slots) inputs: jac (n r values, row-major) = W2 diag(1 - a1^2) W1[:, slots] and
 * pred (n) = W2 a1 + b2, a1 = tanh(W1 x + b1). The completed regressor is written into x.
 * The sums run over the hidden units from 0.0, so one output and one input give the
 * numbers the single-output kernel always gave. */
static PyObject *payload_sensitivity(PyObject *Py_UNUSED(mod), PyObject *const *args,
                                     Py_ssize_t nargs) {
    if (check_nargs(nargs, 7, "payload_sensitivity") < 0) return NULL;
    Py_ssize_t ints[3], slots[MAX_SIZE];
    double u_n[MAX_SIZE], J[MAX_SIZE * MAX_SIZE], pred[MAX_SIZE];
    if (ssize_args(args + 1, 3, ints) < 0) return NULL;
    const Py_ssize_t h = ints[0], nx = ints[1], n = ints[2];
    if (h < 1 || nx < 1 || n < 1 || n > MAX_SIZE) {
        PyErr_Format(PyExc_ValueError, "payload_sensitivity: h = %zd, nx = %zd must be >= 1 "
                     "and n = %zd within 1..%d", h, nx, n, MAX_SIZE);
        return NULL;
    }
    const Py_ssize_t r = index_sequence(args[4], slots, MAX_SIZE, nx, "payload_sensitivity");
    if (r < 0) return NULL;
    if (float_sequence(args[5], u_n, r, r, "payload_sensitivity: u_n") < 0) return NULL;
    Py_buffer pb, xb;
    const Py_ssize_t need = h * nx + h + n * h + n + nx;
    if (PyObject_GetBuffer(args[0], &pb, PyBUF_C_CONTIGUOUS | PyBUF_FORMAT) < 0) return NULL;
    if (pb.itemsize != 8 || !pb.format || strcmp(pb.format, "d") != 0 || pb.len < need * 8) {
        PyBuffer_Release(&pb);
        PyErr_Format(PyExc_ValueError, "payload_sensitivity: the payload must hold at least "
                     "%zd contiguous float64 values", need);
        return NULL;
    }
    if (get_doubles(args[6], &xb, PyBUF_WRITABLE, nx, "x") < 0) {
        PyBuffer_Release(&pb);
        return NULL;
    }
    const double *W1 = (const double *)pb.buf, *b1 = W1 + h * nx, *W2 = b1 + h;
    const double *b2 = W2 + n * h, *x_src = b2 + n;
    double *x = (double *)xb.buf;
    memcpy(x, x_src, (size_t)nx * sizeof(double));
    for (Py_ssize_t c = 0; c < r; c++) x[slots[c]] = u_n[c];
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
    PyBuffer_Release(&pb);
    PyBuffer_Release(&xb);
    PyObject *jac = float_tuple(J, n * r), *out = float_tuple(pred, n);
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

/* floored_solve(J, w, n, r, floor) -> x (r values) or None: x = J^+ w with J's singular
 * values floored at floor (pseudo_inverse.floored_solve, whose reference this computes value
 * for value). J is n x r (row-major); a singular value 0 with floor 0 is left out (None
 * when all are). */
static PyObject *floored_solve(PyObject *Py_UNUSED(mod), PyObject *const *args,
                               Py_ssize_t nargs) {
    static double A[MAX_SIZE * MAX_SIZE], B[MAX_SIZE * MAX_SIZE], R[MAX_SIZE * MAX_SIZE];
    double w[MAX_SIZE], sigma[MAX_SIZE], t[MAX_SIZE], x[MAX_SIZE];
    int have[MAX_SIZE];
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
    if (!any) Py_RETURN_NONE;
    for (Py_ssize_t i = 0; i < r; i++) {
        const double *row = wide ? B + i * q : R + i * q;
        double acc = row[0] * t[0];
        for (Py_ssize_t j = 1; j < q; j++) acc += row[j] * t[j];
        x[i] = acc;
    }
    return float_tuple(x, r);
}

static PyMethodDef module_methods[] = {
    {"payload_sensitivity", (PyCFunction)(void (*)(void))payload_sensitivity, METH_FASTCALL,
     "payload_sensitivity(payload, h, nx, n, slots, u_n, x) -> (jac, pred): d out/d x[slots] "
     "(n x r, row-major) and out of an identifier weights payload."},
    {"floored_solve", (PyCFunction)(void (*)(void))floored_solve, METH_FASTCALL,
     "floored_solve(J, w, n, r, floor) -> x or None: J^+ w, J's singular values floored."},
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
