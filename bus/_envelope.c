/* The run's envelope, sealed and opened in one compiled call each (decisions D3, D92, D99).
 *
 * bus/envelope.py documents the frame and its checks and holds the Python side (the refusal kinds,
 * the exception, the key check); this module is the frame's only implementation:
 *
 *     b"DE" | version u8 | flags u8 | seq u64 big-endian | message | [tag 16 B]
 *
 * The tag is keyed BLAKE2b-128 (RFC 7693) under the run key over the key expression, a NUL and the
 * frame before the tag: byte for byte what hashlib.blake2b(key_expr.encode() + b"\0" + frame, key=key,
 * digest_size=16) gives. A key expression's state after the key's block (and after whole blocks of the
 * key expression) is computed once and copied per frame, so a tag compresses only the blocks that hold
 * the frame; hashlib's BLAKE2b keeps the key's block buffered and compresses it again at every frame.
 *
 * Frames come from the network: every read of one is after a check of its length, nothing is copied
 * into a buffer of fixed size but BLAKE2b's own block (filled at most to its 128 bytes), and a message
 * is returned as a new bytes object of the length the checks computed.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include <math.h>
#include <stdint.h>
#include <string.h>
#include <time.h>

#define BLOCK 128
#define TAG_BYTES 16  /* BLAKE2b-128: forging needs 2^128 tries; half the bytes of HMAC-SHA256, faster to compute */
#define MAX_KEY_BYTES 64 /* BLAKE2b's bound: the key fills at most half of its own block */
#define HEADER_BYTES 12  /* magic, version, flags, seq */
#define TAGGED 0x44450101u   /* "DE", version 1, flags TAGGED: one compare tells a tagged frame of this version */
#define UNTAGGED 0x44450100u
#define SHOWN_KEY_EXPR 80 /* characters of a key expression a replay's message names */

/* ---- BLAKE2b (RFC 7693, section 3) ---- */

static const uint64_t IV[8] = {
    0x6a09e667f3bcc908ULL, 0xbb67ae8584caa73bULL, 0x3c6ef372fe94f82bULL, 0xa54ff53a5f1d36f1ULL,
    0x510e527fade682d1ULL, 0x9b05688c2b3e6c1fULL, 0x1f83d9abfb41bd6bULL, 0x5be0cd19137e2179ULL,
};

static const uint8_t SIGMA[12][16] = {
    {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15},
    {14, 10, 4, 8, 9, 15, 13, 6, 1, 12, 0, 2, 11, 7, 5, 3},
    {11, 8, 12, 0, 5, 2, 15, 13, 10, 14, 3, 6, 7, 1, 9, 4},
    {7, 9, 3, 1, 13, 12, 11, 14, 2, 6, 5, 10, 4, 0, 15, 8},
    {9, 0, 5, 7, 2, 4, 10, 15, 14, 1, 11, 12, 6, 8, 3, 13},
    {2, 12, 6, 10, 0, 11, 8, 3, 4, 13, 7, 5, 15, 14, 1, 9},
    {12, 5, 1, 15, 14, 13, 4, 10, 0, 7, 6, 3, 9, 2, 8, 11},
    {13, 11, 7, 14, 12, 1, 3, 9, 5, 0, 15, 4, 8, 6, 2, 10},
    {6, 15, 14, 9, 11, 3, 0, 8, 12, 2, 13, 7, 1, 4, 10, 5},
    {10, 2, 8, 4, 7, 6, 1, 5, 15, 11, 9, 14, 3, 12, 13, 0},
    {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15},
    {14, 10, 4, 8, 9, 15, 13, 6, 1, 12, 0, 2, 11, 7, 5, 3},
};

/* One key expression's MAC so far: the chain value, the bytes counted, and the last block, kept until
 * more data shows it is not the final one (the final block is compressed with its own flag). */
typedef struct {
    uint64_t h[8];
    uint64_t t;
    size_t used;
    uint8_t buf[BLOCK];
} mac_t;

static inline uint64_t load64le(const uint8_t *p)  /* gcc and clang make this one load on little-endian */
{
    return (uint64_t)p[0] | (uint64_t)p[1] << 8 | (uint64_t)p[2] << 16 | (uint64_t)p[3] << 24 |
           (uint64_t)p[4] << 32 | (uint64_t)p[5] << 40 | (uint64_t)p[6] << 48 | (uint64_t)p[7] << 56;
}

static inline uint64_t load64be(const uint8_t *p)
{
    return (uint64_t)p[0] << 56 | (uint64_t)p[1] << 48 | (uint64_t)p[2] << 40 | (uint64_t)p[3] << 32 |
           (uint64_t)p[4] << 24 | (uint64_t)p[5] << 16 | (uint64_t)p[6] << 8 | (uint64_t)p[7];
}

static inline uint64_t rotr64(uint64_t x, int n) { return x >> n | x << (64 - n); }

#define G(a, b, c, d, x, y)               \
    do {                                  \
        v[a] = v[a] + v[b] + (x);         \
        v[d] = rotr64(v[d] ^ v[a], 32);   \
        v[c] = v[c] + v[d];               \
        v[b] = rotr64(v[b] ^ v[c], 24);   \
        v[a] = v[a] + v[b] + (y);         \
        v[d] = rotr64(v[d] ^ v[a], 16);   \
        v[c] = v[c] + v[d];               \
        v[b] = rotr64(v[b] ^ v[c], 63);   \
    } while (0)

#define ROUND(r)                                              \
    do {                                                      \
        G(0, 4, 8, 12, m[SIGMA[r][0]], m[SIGMA[r][1]]);       \
        G(1, 5, 9, 13, m[SIGMA[r][2]], m[SIGMA[r][3]]);       \
        G(2, 6, 10, 14, m[SIGMA[r][4]], m[SIGMA[r][5]]);      \
        G(3, 7, 11, 15, m[SIGMA[r][6]], m[SIGMA[r][7]]);      \
        G(0, 5, 10, 15, m[SIGMA[r][8]], m[SIGMA[r][9]]);      \
        G(1, 6, 11, 12, m[SIGMA[r][10]], m[SIGMA[r][11]]);    \
        G(2, 7, 8, 13, m[SIGMA[r][12]], m[SIGMA[r][13]]);     \
        G(3, 4, 9, 14, m[SIGMA[r][14]], m[SIGMA[r][15]]);     \
    } while (0)

/* F of RFC 7693 section 3.2 over one block; t is the byte count including this block. */
static void compress(uint64_t h[8], const uint8_t block[BLOCK], uint64_t t, int last)
{
    uint64_t m[16], v[16];
    for (int i = 0; i < 16; i++)
        m[i] = load64le(block + 8 * i);
    for (int i = 0; i < 8; i++) {
        v[i] = h[i];
        v[i + 8] = IV[i];
    }
    v[12] ^= t;  /* the counter's high word stays zero: a frame is far below 2^64 bytes */
    if (last)
        v[14] = ~v[14];
    /* rounds written out: SIGMA's indices become constants and the message words stay in registers */
    ROUND(0); ROUND(1); ROUND(2); ROUND(3); ROUND(4); ROUND(5);
    ROUND(6); ROUND(7); ROUND(8); ROUND(9); ROUND(10); ROUND(11);
    for (int i = 0; i < 8; i++)
        h[i] ^= v[i] ^ v[i + 8];
}

/* Absorbs n bytes; a full block is compressed only once more data follows it. */
static void mac_update(mac_t *mac, const uint8_t *p, size_t n)
{
    while (n > 0) {
        if (mac->used == BLOCK) {
            mac->t += BLOCK;
            compress(mac->h, mac->buf, mac->t, 0);
            mac->used = 0;
        }
        if (mac->used == 0 && n > BLOCK) {  /* a whole block of the input, not its last: no copy */
            mac->t += BLOCK;
            compress(mac->h, p, mac->t, 0);
            p += BLOCK;
            n -= BLOCK;
            continue;
        }
        size_t take = BLOCK - mac->used < n ? BLOCK - mac->used : n;
        memcpy(mac->buf + mac->used, p, take);
        mac->used += take;
        p += take;
        n -= take;
    }
}

static void mac_final(mac_t *mac, uint8_t out[TAG_BYTES])
{
    mac->t += mac->used;
    memset(mac->buf + mac->used, 0, BLOCK - mac->used);
    compress(mac->h, mac->buf, mac->t, 1);
    for (int i = 0; i < TAG_BYTES; i++)
        out[i] = (uint8_t)(mac->h[i / 8] >> (8 * (i % 8)));
}

/* The state after the key's block and the key expression with its NUL (keyed BLAKE2b-128, RFC 7693
 * section 3.3: parameter block of digest length 16 and key length, the key padded to a block). The key's
 * block is compressed here: a NUL always follows it. Raises for a key expression that is not UTF-8. */
static int mac_prekey(mac_t *mac, PyObject *key, PyObject *key_expr)
{
    Py_ssize_t key_len = PyBytes_GET_SIZE(key), expr_len;
    const char *expr = PyUnicode_AsUTF8AndSize(key_expr, &expr_len);
    if (expr == NULL)
        return -1;
    for (int i = 0; i < 8; i++)
        mac->h[i] = IV[i];
    mac->h[0] ^= 0x01010000u ^ ((uint64_t)key_len << 8) ^ TAG_BYTES;
    memset(mac->buf, 0, BLOCK);
    memcpy(mac->buf, PyBytes_AS_STRING(key), (size_t)key_len);  /* at most MAX_KEY_BYTES: checked at init */
    mac->t = BLOCK;
    compress(mac->h, mac->buf, mac->t, 0);
    mac->used = 0;
    mac_update(mac, (const uint8_t *)expr, (size_t)expr_len);
    mac_update(mac, (const uint8_t *)"", 1);
    return 0;
}

/* The tag of n bytes under a pre-keyed state, which stays as it was. */
static void mac_tag(const mac_t *prekeyed, const uint8_t *p, size_t n, uint8_t out[TAG_BYTES])
{
    mac_t mac = *prekeyed;
    mac_update(&mac, p, n);
    mac_final(&mac, out);
}

/* ---- what the Python side provides: the refusal kinds and their exception (bus/envelope.py) ---- */

enum { MALFORMED, FORGED, REPLAYED, STALE, N_REFUSALS };
static const char *const REFUSAL_NAMES[N_REFUSALS] = {"malformed", "forged", "replayed", "stale"};
static PyObject *envelope_error;  /* EnvelopeError(reason, message) */
static PyObject *refusals[N_REFUSALS];

static PyObject *refuse_with(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    (void)module;
    if (nargs != 2 || !PyType_Check(args[0])) {
        PyErr_SetString(PyExc_TypeError, "refuse_with(EnvelopeError, Refusal): the exception type and the enum");
        return NULL;
    }
    PyObject *found[N_REFUSALS];
    for (int k = 0; k < N_REFUSALS; k++) {
        found[k] = PyObject_GetAttrString(args[1], REFUSAL_NAMES[k]);
        if (found[k] == NULL) {
            while (k-- > 0)
                Py_DECREF(found[k]);
            return NULL;
        }
    }
    Py_INCREF(args[0]);
    Py_XSETREF(envelope_error, args[0]);
    for (int k = 0; k < N_REFUSALS; k++)
        Py_XSETREF(refusals[k], found[k]);
    Py_RETURN_NONE;
}

/* Raises EnvelopeError(kind, message), stealing the message; NULL always. */
static PyObject *refuse(int kind, PyObject *message)
{
    if (message == NULL)
        return NULL;
    if (envelope_error == NULL) {
        Py_DECREF(message);
        PyErr_SetString(PyExc_RuntimeError, "bus._envelope: refuse_with() was not called (import bus.envelope)");
        return NULL;
    }
    PyObject *exc = PyObject_CallFunctionObjArgs(envelope_error, refusals[kind], message, NULL);
    Py_DECREF(message);
    if (exc != NULL) {
        PyErr_SetObject((PyObject *)Py_TYPE(exc), exc);
        Py_DECREF(exc);
    }
    return NULL;
}

/* ---- the clock: the wall clock, as time.time() reads it ---- */

static int wall_clock(struct timespec *ts)
{
    if (clock_gettime(CLOCK_REALTIME, ts) != 0) {
        PyErr_SetFromErrno(PyExc_OSError);
        return -1;
    }
    return 0;
}

/* ---- Prekeyed: one key expression's state, the bare tag (the bench's floor) and the sealer's cache ---- */

typedef struct {
    PyObject_HEAD
    mac_t mac;
} Prekeyed;

static PyTypeObject PrekeyedType;

/* Keys reach the types checked by bus.envelope.check_key; this guards the copy into the key's block. */
static int key_arg(PyObject *key, int none_allowed)
{
    if (key == Py_None && none_allowed)
        return 0;
    if (!PyBytes_Check(key)) {
        PyErr_Format(PyExc_TypeError, "envelope key: bytes, not %.80s", Py_TYPE(key)->tp_name);
        return -1;
    }
    if (PyBytes_GET_SIZE(key) < 1 || PyBytes_GET_SIZE(key) > MAX_KEY_BYTES) {  /* its length only: it is secret */
        PyErr_Format(PyExc_ValueError, "envelope key: %zd bytes; 1 to %d", PyBytes_GET_SIZE(key), MAX_KEY_BYTES);
        return -1;
    }
    return 0;
}

static int key_expr_arg(PyObject *key_expr)
{
    if (!PyUnicode_Check(key_expr)) {
        PyErr_Format(PyExc_TypeError, "key expression: a str, not %.80s", Py_TYPE(key_expr)->tp_name);
        return -1;
    }
    return 0;
}

static Prekeyed *prekeyed_new(PyObject *key, PyObject *key_expr)
{
    Prekeyed *self = PyObject_New(Prekeyed, &PrekeyedType);
    if (self != NULL && mac_prekey(&self->mac, key, key_expr) < 0)
        Py_CLEAR(self);
    return self;
}

static PyObject *Prekeyed_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    (void)type;
    PyObject *key, *key_expr;
    static char *names[] = {"key", "key_expr", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OO:Prekeyed", names, &key, &key_expr) || key_arg(key, 0) < 0 ||
        key_expr_arg(key_expr) < 0)
        return NULL;
    return (PyObject *)prekeyed_new(key, key_expr);
}

static PyObject *Prekeyed_tag(Prekeyed *self, PyObject *data)
{
    Py_buffer view;
    if (PyObject_GetBuffer(data, &view, PyBUF_SIMPLE) < 0)
        return NULL;
    PyObject *out = PyBytes_FromStringAndSize(NULL, TAG_BYTES);
    if (out != NULL)
        mac_tag(&self->mac, view.buf, (size_t)view.len, (uint8_t *)PyBytes_AS_STRING(out));
    PyBuffer_Release(&view);
    return out;
}

static PyMethodDef Prekeyed_methods[] = {
    {"tag", (PyCFunction)Prekeyed_tag, METH_O, "tag(data) -> the 16-byte tag of data on this key expression"},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject PrekeyedType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "bus._envelope.Prekeyed",
    .tp_basicsize = sizeof(Prekeyed),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Prekeyed(key, key_expr): keyed BLAKE2b-128 that has absorbed the key's block, the key expression "
              "and a NUL; tag(data) is the envelope's tag of a frame data (without its tag)",
    .tp_new = Prekeyed_new,
    .tp_methods = Prekeyed_methods,
};

/* ---- Sealer ---- */

typedef struct {
    PyObject_HEAD
    PyObject *key;    /* bytes, or NULL: untagged frames */
    PyObject *keyed;  /* dict: key expression -> Prekeyed */
    unsigned long long seq;
} Sealer;

static PyObject *Sealer_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    (void)args;
    (void)kwds;
    Sealer *self = (Sealer *)type->tp_alloc(type, 0);
    if (self != NULL && (self->keyed = PyDict_New()) == NULL)
        Py_CLEAR(self);
    return (PyObject *)self;
}

static int Sealer_init(Sealer *self, PyObject *args, PyObject *kwds)
{
    PyObject *key;
    static char *names[] = {"key", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O:Sealer", names, &key) || key_arg(key, 1) < 0)
        return -1;
    Py_XSETREF(self->key, key == Py_None ? NULL : Py_NewRef(key));
    PyDict_Clear(self->keyed);  /* states under another key, if __init__ runs again */
    self->seq = 0;
    return 0;
}

static void Sealer_dealloc(Sealer *self)
{
    Py_XDECREF(self->key);
    Py_XDECREF(self->keyed);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *Sealer_seal(Sealer *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "seal(key_expr, message)");
        return NULL;
    }
    PyObject *key_expr = args[0], *out = NULL;
    if (key_expr_arg(key_expr) < 0)
        return NULL;
    Prekeyed *keyed = NULL;  /* a reference of our own: nothing below depends on the dict keeping it */
    if (self->key != NULL) {
        keyed = (Prekeyed *)PyDict_GetItemWithError(self->keyed, key_expr);  /* only ours go in */
        if (keyed != NULL)
            Py_INCREF(keyed);
        else if (PyErr_Occurred() || (keyed = prekeyed_new(self->key, key_expr)) == NULL)
            return NULL;
        else if (PyDict_SetItem(self->keyed, key_expr, (PyObject *)keyed) < 0) {
            Py_DECREF(keyed);
            return NULL;
        }
    }
    Py_buffer view;
    if (PyObject_GetBuffer(args[1], &view, PyBUF_SIMPLE) < 0) {
        Py_XDECREF(keyed);
        return NULL;
    }
    struct timespec ts;
    if (view.len > PY_SSIZE_T_MAX - HEADER_BYTES - TAG_BYTES) {
        PyErr_SetString(PyExc_OverflowError, "seal: message too long");
        goto done;
    }
    if (self->seq == UINT64_MAX) {
        PyErr_SetString(PyExc_OverflowError, "seal: seq at its largest value");
        goto done;
    }
    if (wall_clock(&ts) < 0)
        goto done;
    /* seq = max(last + 1, the wall clock in microseconds) */
    unsigned long long seq = (unsigned long long)ts.tv_sec * 1000000u + (unsigned long long)ts.tv_nsec / 1000u;
    if (seq <= self->seq)
        seq = self->seq + 1;
    Py_ssize_t covered = HEADER_BYTES + view.len;
    out = PyBytes_FromStringAndSize(NULL, covered + (keyed != NULL ? TAG_BYTES : 0));
    if (out == NULL)
        goto done;
    uint8_t *p = (uint8_t *)PyBytes_AS_STRING(out);
    uint32_t head = keyed != NULL ? TAGGED : UNTAGGED;
    for (int i = 0; i < 4; i++)
        p[i] = (uint8_t)(head >> (24 - 8 * i));
    for (int i = 0; i < 8; i++)
        p[4 + i] = (uint8_t)(seq >> (56 - 8 * i));
    memcpy(p + HEADER_BYTES, view.buf, (size_t)view.len);
    if (keyed != NULL)
        mac_tag(&keyed->mac, p, (size_t)covered, p + covered);
    self->seq = seq;
done:
    PyBuffer_Release(&view);
    Py_XDECREF(keyed);
    return out;
}

static PyMethodDef Sealer_methods[] = {
    {"seal", (PyCFunction)(void (*)(void))Sealer_seal, METH_FASTCALL,
     "seal(key_expr, message) -> the frame of message on key_expr"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef Sealer_members[] = {
    {"key", T_OBJECT, offsetof(Sealer, key), READONLY, "the run key (None: untagged frames)"},
    {"_seq", T_ULONGLONG, offsetof(Sealer, seq), 0, "the last seq sealed"},
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject SealerType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "bus._envelope.Sealer",
    .tp_basicsize = sizeof(Sealer),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "Sealer(key): seals frames under key (bytes of 1 to 64, or None)",
    .tp_new = Sealer_new,
    .tp_init = (initproc)Sealer_init,
    .tp_dealloc = (destructor)Sealer_dealloc,
    .tp_methods = Sealer_methods,
    .tp_members = Sealer_members,
};

/* ---- Opener ---- */

/* What an opener knows of a key expression it accepted a frame on. */
typedef struct {
    PyObject_HEAD
    mac_t mac;  /* its pre-keyed state; set only in a keyed opener, whose every entry is keyed (a new key
                 * clears the entries) */
    uint64_t last;  /* the last seq accepted */
} Heard;

static PyTypeObject HeardType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "bus._envelope.Heard",
    .tp_basicsize = sizeof(Heard),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "an opener's state of one key expression",
};

typedef struct {
    PyObject_HEAD
    PyObject *key;    /* bytes, or NULL: tags are not checked */
    PyObject *heard;  /* dict: key expression -> Heard; only authentic frames' key expressions enter */
    double window_s;
} Opener;

static PyObject *Opener_new(PyTypeObject *type, PyObject *args, PyObject *kwds)
{
    (void)args;
    (void)kwds;
    Opener *self = (Opener *)type->tp_alloc(type, 0);
    if (self != NULL && (self->heard = PyDict_New()) == NULL)
        Py_CLEAR(self);
    return (PyObject *)self;
}

static int Opener_init(Opener *self, PyObject *args, PyObject *kwds)
{
    PyObject *key;
    double window_s;
    static char *names[] = {"key", "window_s", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "Od:Opener", names, &key, &window_s) || key_arg(key, 1) < 0)
        return -1;
    Py_XSETREF(self->key, key == Py_None ? NULL : Py_NewRef(key));
    PyDict_Clear(self->heard);
    self->window_s = window_s;
    return 0;
}

static void Opener_dealloc(Opener *self)
{
    Py_XDECREF(self->key);
    Py_XDECREF(self->heard);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *stale_message(uint64_t seq, double window_s)
{
    char *stamp = PyOS_double_to_string((double)seq / 1e6, 'f', 3, 0, NULL);
    char *window = PyOS_double_to_string(window_s, 'f', 0, 0, NULL);
    PyObject *message = NULL;
    if (stamp != NULL && window != NULL)
        message = PyUnicode_FromFormat("envelope: stamp %s s is outside the %s s window of this receiver's clock",
                                       stamp, window);
    else
        PyErr_NoMemory();
    PyMem_Free(stamp);
    PyMem_Free(window);
    return message;
}

static PyObject *replayed_message(uint64_t seq, PyObject *key_expr)
{
    PyObject *shown = PyUnicode_Substring(key_expr, 0, SHOWN_KEY_EXPR), *message = NULL;
    if (shown != NULL) {
        message = PyUnicode_FromFormat("envelope: seq %llu already seen on %U", (unsigned long long)seq, shown);
        Py_DECREF(shown);
    }
    return message;
}

static PyObject *bad_header_message(const uint8_t *p)
{
    PyObject *head = PyBytes_FromStringAndSize((const char *)p, 4), *message = NULL;
    if (head != NULL) {
        message = PyUnicode_FromFormat("envelope: bad header %R", head);
        Py_DECREF(head);
    }
    return message;
}

/* Equal tags, in a time that does not depend on where they differ. */
static int same_tag(const uint8_t *a, const uint8_t *b)
{
    uint8_t diff = 0;
    for (int i = 0; i < TAG_BYTES; i++)
        diff |= a[i] ^ b[i];
    return diff == 0;
}

static PyObject *Opener_open(Opener *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "open(key_expr, data)");
        return NULL;
    }
    PyObject *key_expr = args[0], *out = NULL;
    if (key_expr_arg(key_expr) < 0)
        return NULL;
    Py_buffer view;
    if (PyObject_GetBuffer(args[1], &view, PyBUF_SIMPLE) < 0)
        return NULL;
    Heard *heard = NULL;
    const uint8_t *p = view.buf;
    Py_ssize_t n = view.len, end;
    if (n < HEADER_BYTES) {
        refuse(MALFORMED, PyUnicode_FromFormat("envelope: truncated (%zd bytes)", n));
        goto done;
    }
    uint32_t head = (uint32_t)(load64be(p) >> 32);
    uint64_t seq = load64be(p + 4);
    /* a reference of our own (only ours go in): nothing below depends on the dict keeping it */
    heard = (Heard *)PyDict_GetItemWithError(self->heard, key_expr);
    if (heard == NULL && PyErr_Occurred())
        goto done;
    Py_XINCREF(heard);
    mac_t mac;  /* a first frame's pre-keyed state, computed here; a known key expression's is heard's */
    if (head == TAGGED) {
        end = n - TAG_BYTES;
        if (end < HEADER_BYTES) {
            refuse(MALFORMED, PyUnicode_FromString("envelope: truncated tag"));
            goto done;
        }
        if (self->key != NULL) {
            uint8_t tag[TAG_BYTES];
            if (heard == NULL && mac_prekey(&mac, self->key, key_expr) < 0)
                goto done;
            mac_tag(heard != NULL ? &heard->mac : &mac, p, (size_t)end, tag);  /* copies the state itself */
            if (!same_tag(tag, p + end)) {
                refuse(FORGED, PyUnicode_FromString("envelope: tag does not verify under the run key"));
                goto done;
            }
        }
    }
    else if (head != UNTAGGED) {
        refuse(MALFORMED, bad_header_message(p));
        goto done;
    }
    else if (self->key != NULL) {
        refuse(FORGED, PyUnicode_FromString("envelope: untagged frame where the run key is required"));
        goto done;
    }
    else
        end = n;
    struct timespec ts;
    if (wall_clock(&ts) < 0)
        goto done;
    /* in seconds as doubles, as the sender's clock is compared with the receiver's (rounding under 1 us) */
    if (fabs((double)seq * 1e-6 - ((double)ts.tv_sec + (double)ts.tv_nsec * 1e-9)) > self->window_s) {
        refuse(STALE, stale_message(seq, self->window_s));
        goto done;
    }
    if (heard == NULL) {  /* authentic (if keyed): a key expression of the run */
        Heard *entry = PyObject_New(Heard, &HeardType);
        if (entry == NULL)
            goto done;
        if (self->key != NULL)
            entry->mac = mac;
        entry->last = seq;
        int stored = PyDict_SetItem(self->heard, key_expr, (PyObject *)entry);
        Py_DECREF(entry);
        if (stored < 0)
            goto done;
    }
    else if (seq > heard->last)
        heard->last = seq;
    else {
        refuse(REPLAYED, replayed_message(seq, key_expr));
        goto done;
    }
    out = PyBytes_FromStringAndSize((const char *)p + HEADER_BYTES, end - HEADER_BYTES);
done:
    PyBuffer_Release(&view);
    Py_XDECREF(heard);
    return out;
}

static PyMethodDef Opener_methods[] = {
    {"open", (PyCFunction)(void (*)(void))Opener_open, METH_FASTCALL,
     "open(key_expr, data) -> the message inside data received on key_expr; EnvelopeError if refused"},
    {NULL, NULL, 0, NULL},
};

static PyMemberDef Opener_members[] = {
    {"key", T_OBJECT, offsetof(Opener, key), READONLY, "the run key (None: tags are not checked)"},
    {"window_s", T_DOUBLE, offsetof(Opener, window_s), READONLY, "the stamp window around this clock, in s"},
    {NULL, 0, 0, 0, NULL},
};

static PyTypeObject OpenerType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "bus._envelope.Opener",
    .tp_basicsize = sizeof(Opener),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "Opener(key, window_s): opens frames, requiring tags under key (bytes of 1 to 64) or, with None, "
              "reading both kinds",
    .tp_new = Opener_new,
    .tp_init = (initproc)Opener_init,
    .tp_dealloc = (destructor)Opener_dealloc,
    .tp_methods = Opener_methods,
    .tp_members = Opener_members,
};

/* ---- the module ---- */

static PyMethodDef module_methods[] = {
    {"refuse_with", (PyCFunction)(void (*)(void))refuse_with, METH_FASTCALL,
     "refuse_with(EnvelopeError, Refusal): the exception a refused frame raises, and its reasons"},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module_def = {
    PyModuleDef_HEAD_INIT,
    .m_name = "bus._envelope",
    .m_doc = "The run's envelope, compiled: seal and open as one call each (bus/envelope.py, decisions D99)",
    .m_size = -1,
    .m_methods = module_methods,
};

PyMODINIT_FUNC PyInit__envelope(void)
{
    PyTypeObject *types[] = {&PrekeyedType, &SealerType, &HeardType, &OpenerType};
    for (size_t k = 0; k < sizeof types / sizeof types[0]; k++)
        if (PyType_Ready(types[k]) < 0)
            return NULL;
    PyObject *module = PyModule_Create(&module_def);
    if (module == NULL)
        return NULL;
    if (PyModule_AddObjectRef(module, "Prekeyed", (PyObject *)&PrekeyedType) < 0 ||
        PyModule_AddObjectRef(module, "Sealer", (PyObject *)&SealerType) < 0 ||
        PyModule_AddObjectRef(module, "Opener", (PyObject *)&OpenerType) < 0 ||
        PyModule_AddIntConstant(module, "TAG_BYTES", TAG_BYTES) < 0) {
        Py_DECREF(module);
        return NULL;
    }
    return module;
}
