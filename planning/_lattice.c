/* A* over (cell, heading): the target's path searched together with where the herder must stand.
 *
 * Python-facing contract (planning/herder_room.py is the only caller):
 *
 *   search(cost, allowed, turning, H, W, start, goal, max_turn, turn_cost)
 *       cost: C-contiguous float64 H*W cell costs (+inf or NaN = blocked for the target).
 *       allowed: C-contiguous uint8 8*H*W; allowed[a*H*W + v] = 1 when the target may be at cell v
 *       having arrived moving in heading a (the herder, behind it along a, keeps its room).
 *       Headings a = 0..7 are 45-degree steps: (dr, dc) = DR[a], DC[a].
 *       turning: the same for the eight directions halfway between headings m and m + 1 (mod 8).
 *       A state is (v, a). The start may be left in any heading a with allowed[a, start]; the goal is
 *       reached in any allowed heading. Moving from (u, a) to the neighbour v = u + step(b) costs
 *       len(b) * cost[v] + turn_cost * turn(a, b), where turn is the heading change in 45-degree steps
 *       (0..4); turns above max_turn are not allowed; a turn needs room at its corner u for every
 *       direction it sweeps (the halfway ones in turning, any heading between a and b in allowed: a
 *       smooth curve through u points between a and b there); diagonal moves past a blocked orthogonal
 *       cell are not allowed. The octile distance times the smallest finite cost is the heuristic (admissible).
 *       Returns (path_cost, path, headings, expanded): int32 bytes of flat cells and of headings, start
 *       to goal (the start's heading is the first move's), or (inf, b"", b"", expanded) if none exists.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define SQRT2 1.4142135623730951

static const int DR[8] = {0, 1, 1, 1, 0, -1, -1, -1};
static const int DC[8] = {1, 1, 0, -1, -1, -1, 0, 1};

typedef struct {
    double f;
    int32_t s; /* state = a * N + v */
} item;

typedef struct {
    item *a;
    Py_ssize_t n, cap;
} heap;

static int push(heap *h, double f, int32_t s) {
    if (h->n == h->cap) {
        Py_ssize_t cap = h->cap ? h->cap * 2 : 4096;
        item *a = (item *)realloc(h->a, (size_t)cap * sizeof(item));
        if (!a) return -1;
        h->a = a;
        h->cap = cap;
    }
    Py_ssize_t i = h->n++;
    while (i > 0) {
        Py_ssize_t p = (i - 1) >> 1;
        if (h->a[p].f <= f) break;
        h->a[i] = h->a[p];
        i = p;
    }
    h->a[i].f = f;
    h->a[i].s = s;
    return 0;
}

static item pop(heap *h) {
    item top = h->a[0];
    item last = h->a[--h->n];
    Py_ssize_t i = 0;
    for (;;) {
        Py_ssize_t l = 2 * i + 1, r = l + 1, m = i;
        double fm = last.f;
        if (l < h->n && h->a[l].f < fm) { m = l; fm = h->a[l].f; }
        if (r < h->n && h->a[r].f < fm) m = r;
        if (m == i) break;
        h->a[i] = h->a[m];
        i = m;
    }
    if (h->n > 0) h->a[i] = last;
    return top;
}

static double octile(int r, int c, int tr, int tc) {
    int dr = abs(r - tr), dc = abs(c - tc);
    int lo = dr < dc ? dr : dc, hi = dr < dc ? dc : dr;
    return (double)(hi - lo) + SQRT2 * (double)lo;
}

static int turn(int a, int b) {
    int d = abs(a - b);
    return d > 4 ? 8 - d : d;
}

/* The corner u of a turn from heading a to b keeps the herder's room in every direction swept between. */
static int turn_keeps_room(const uint8_t *allowed, const uint8_t *turning, Py_ssize_t N, int a, int b, int32_t u) {
    const int step = ((b - a + 8) % 8) <= 4 ? 1 : 7; /* the short way round (+1 or -1 mod 8) */
    for (int c = a; c != b; c = (c + step) % 8) {
        const int next = (c + step) % 8;
        const int halfway = step == 1 ? c : next;
        if (!turning[(Py_ssize_t)halfway * N + u]) return 0;
        if (next != b && !allowed[(Py_ssize_t)next * N + u]) return 0;
    }
    return 1;
}

static PyObject *py_search(PyObject *self, PyObject *args) {
    Py_buffer cost_buf, allowed_buf, turning_buf;
    int H, W, start, goal, max_turn;
    double turn_cost;
    if (!PyArg_ParseTuple(args, "y*y*y*iiiiid", &cost_buf, &allowed_buf, &turning_buf, &H, &W, &start, &goal,
                          &max_turn, &turn_cost))
        return NULL;
    const Py_ssize_t N = (Py_ssize_t)H * W;
    PyObject *result = NULL;
    double *g = NULL;
    int32_t *parent = NULL;
    uint8_t *closed = NULL;
    heap h = {NULL, 0, 0};
    if (H < 1 || W < 1 || cost_buf.len != N * (Py_ssize_t)sizeof(double) || allowed_buf.len != 8 * N || turning_buf.len != 8 * N ||
        start < 0 || start >= N || goal < 0 || goal >= N || max_turn < 0 || max_turn > 4 || !(turn_cost >= 0)) {
        PyErr_SetString(PyExc_ValueError, "lattice search: bad sizes or arguments");
        goto done;
    }
    const double *cost = (const double *)cost_buf.buf;
    const uint8_t *allowed = (const uint8_t *)allowed_buf.buf;
    const uint8_t *turning = (const uint8_t *)turning_buf.buf;
    double cmin = INFINITY;
    for (Py_ssize_t v = 0; v < N; v++)
        if (cost[v] < cmin) cmin = cost[v];
    if (!(cmin > 0) || !isfinite(cmin)) {
        PyErr_SetString(PyExc_ValueError, "lattice search: costs must be > 0 with at least one finite");
        goto done;
    }
    g = (double *)malloc((size_t)(8 * N) * sizeof(double));
    parent = (int32_t *)malloc((size_t)(8 * N) * sizeof(int32_t));
    closed = (uint8_t *)calloc((size_t)(8 * N), 1);
    if (!g || !parent || !closed) {
        PyErr_NoMemory();
        goto done;
    }
    for (Py_ssize_t i = 0; i < 8 * N; i++) g[i] = INFINITY;
    const int sr = start / W, sc = start % W, tr = goal / W, tc = goal % W;
    /* The start in every heading it may be left in: the first move's heading is the herder's side. */
    for (int a = 0; a < 8; a++) {
        Py_ssize_t s = (Py_ssize_t)a * N + start;
        if (!allowed[s]) continue;
        g[s] = 0.0;
        parent[s] = -1;
        if (push(&h, cmin * octile(sr, sc, tr, tc), (int32_t)s) < 0) { PyErr_NoMemory(); goto done; }
    }
    long long expanded = 0;
    int32_t found = -1;
    while (h.n > 0) {
        item it = pop(&h);
        const int32_t s = it.s;
        if (closed[s]) continue;
        closed[s] = 1;
        expanded++;
        const int a = (int)(s / N);
        const int32_t u = (int32_t)(s % N);
        if (u == goal) { found = s; break; }
        const int ur = u / W, uc = u % W;
        for (int b = 0; b < 8; b++) {
            /* The start's own heading is only what it is left in: the first move must keep it. */
            if (u == start && parent[s] == -1 ? b != a : turn(a, b) > max_turn) continue;
            const int vr = ur + DR[b], vc = uc + DC[b];
            if (vr < 0 || vr >= H || vc < 0 || vc >= W) continue;
            const int32_t v = vr * W + vc;
            if (!(cost[v] < INFINITY)) continue;
            if (DR[b] && DC[b] && (!(cost[ur * W + vc] < INFINITY) || !(cost[vr * W + uc] < INFINITY))) continue;
            const Py_ssize_t t = (Py_ssize_t)b * N + v;
            if (!allowed[t] || closed[t]) continue;
            if (b != a && !turn_keeps_room(allowed, turning, N, a, b, u)) continue;
            const double step = (DR[b] && DC[b]) ? SQRT2 : 1.0;
            const double gn = g[s] + step * cost[v] + turn_cost * turn(a, b);
            if (gn < g[t]) {
                g[t] = gn;
                parent[t] = s;
                if (push(&h, gn + cmin * octile(vr, vc, tr, tc), (int32_t)t) < 0) { PyErr_NoMemory(); goto done; }
            }
        }
    }
    if (found < 0) {
        result = Py_BuildValue("(dy#y#L)", INFINITY, "", (Py_ssize_t)0, "", (Py_ssize_t)0, expanded);
        goto done;
    }
    Py_ssize_t k = 0;
    for (int32_t s = found; s != -1; s = parent[s]) k++;
    int32_t *cells = (int32_t *)malloc((size_t)k * sizeof(int32_t));
    int32_t *heads = (int32_t *)malloc((size_t)k * sizeof(int32_t));
    if (!cells || !heads) {
        free(cells);
        free(heads);
        PyErr_NoMemory();
        goto done;
    }
    Py_ssize_t i = k;
    for (int32_t s = found; s != -1; s = parent[s]) {
        i--;
        cells[i] = (int32_t)(s % N);
        heads[i] = (int32_t)(s / N);
    }
    result = Py_BuildValue("(dy#y#L)", g[found], (const char *)cells, k * (Py_ssize_t)sizeof(int32_t),
                           (const char *)heads, k * (Py_ssize_t)sizeof(int32_t), expanded);
    free(cells);
    free(heads);
done:
    free(g);
    free(parent);
    free(closed);
    free(h.a);
    PyBuffer_Release(&cost_buf);
    PyBuffer_Release(&allowed_buf);
    PyBuffer_Release(&turning_buf);
    return result;
}

static PyMethodDef methods[] = {
    {"search", py_search, METH_VARARGS, "A* over (cell, heading); see the file's comment."},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_lattice",
                                    "A* over (cell, heading) for the herder's room.", -1, methods};

PyMODINIT_FUNC PyInit__lattice(void) { return PyModule_Create(&module); }
