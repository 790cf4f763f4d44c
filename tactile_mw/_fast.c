/* The per-sample hot path of tactile-mw ports, compiled: encode and decode of frames whose header is
 * already known, the publisher's send and the inline subscriber's delivery.
 *
 * Everything here is an accelerator of tactile_mw/messages.py and tactile_mw/ports.py, never a second
 * implementation of their rules: whatever is not the plain common case (a header not seen yet, a value
 * that needs converting, a truncated or corrupted frame, a non-finite float) is handed to the Python code,
 * which decides, raises and caches exactly as it does without this module. So the two paths cannot
 * disagree on what is accepted; tests/middleware/test_fast_path.py checks that they do not.
 *
 * Frame layout (little endian), as in docs/wire-format.md:
 *     "TMW3" | u32 header length | u64 seq | f64 stamp | u64 source | header (JSON) | array bytes ...
 * and nothing after the last array: a frame's size is exactly what its prefix and header declare.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <structmember.h>

#include <math.h>
#include <string.h>
#include <time.h>

#define NPY_NO_DEPRECATED_API NPY_1_20_API_VERSION
#include <numpy/arrayobject.h>

#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ != __ORDER_LITTLE_ENDIAN__
#error "tactile_mw._fast assumes a little-endian host; without it tactile-mw runs its pure-Python path"
#endif

#define MAGIC "TMW3"
#define PREFIX 32

static PyObject *str_dict;        /* "__dict__" */
static PyObject *str_fields_set;  /* "__pydantic_fields_set__" */
static PyObject *str_extra;       /* "__pydantic_extra__" */
static PyObject *str_private;     /* "__pydantic_private__" */
static PyObject *str_layouts;     /* "layouts" */
static PyObject *str_head_of;     /* "head_of" */
static PyObject *str_encode;      /* "encode" */
static PyObject *str_decode;      /* "decode" */
static PyObject *str_seq;         /* "seq" */
static PyObject *str_stamp;       /* "stamp" */
static PyObject *str_payload;     /* "payload" */
static PyObject *str_to_bytes;    /* "to_bytes" */
static PyObject *str_key_expr;    /* "key_expr" */
static PyObject *empty_tuple;
static PyObject *zero;            /* 0, the source of a frame encoded outside a port */

/* ------------------------------------------------------------------------------------- small helpers */

/* Where a slot (``__slots__`` entry) of ``type`` lives in its instances; -1 if ``name`` is not one. */
static Py_ssize_t
slot_offset(PyTypeObject *type, PyObject *name)
{
    PyObject *descr = _PyType_Lookup(type, name);
    if (descr == NULL || !Py_IS_TYPE(descr, &PyMemberDescr_Type))
        return -1;
    PyMemberDef *def = ((PyMemberDescrObject *)descr)->d_member;
    if (def->type != T_OBJECT_EX || (def->flags & READONLY))
        return -1;
    return def->offset;
}

/* Set a slot of a fresh object, whose slot is still empty; falls back to generic setattr. */
static int
set_slot(PyObject *obj, Py_ssize_t offset, PyObject *name, PyObject *value)
{
    if (offset < 0)
        return PyObject_GenericSetAttr(obj, name, value);
    PyObject **slot = (PyObject **)((char *)obj + offset);
    Py_INCREF(value);
    Py_XSETREF(*slot, value);
    return 0;
}

static PyObject *
instance_dict(PyObject *obj)
{
    PyObject *values = PyObject_GenericGetDict(obj, NULL);
    if (values != NULL && !PyDict_Check(values)) {
        Py_DECREF(values);
        PyErr_SetString(PyExc_TypeError, "message __dict__ is not a dict");
        return NULL;
    }
    return values;
}

/* ------------------------------------------------------------------------------------------- Codec */

typedef struct {
    PyObject *name;
    PyArray_Descr *descr;
    int ndim;
    npy_intp dims[NPY_MAXDIMS];
    Py_ssize_t offset;
    Py_ssize_t nbytes;
    int finite; /* 0: any value; else the type_num whose values must be finite */
} ArraySlot;

typedef struct {
    PyObject_HEAD
    PyObject *cls;        /* the message type */
    PyObject *codec;      /* its tactile_mw.messages._Codec: the rules, the caches, the fallbacks */
    PyObject *plain;      /* tuple of plain field names, in header order */
    PyObject *arrays;     /* tuple of array field names */
    PyObject *field_names;/* frozenset: every message's __pydantic_fields_set__ is a copy */
    Py_ssize_t n_arrays;
    Py_ssize_t fields_set_at, extra_at, private_at; /* slot offsets in messages, or -1 */

    /* Encoder: the last layout sent and its header bytes. */
    PyObject *enc_head;   /* bytes or NULL */
    PyObject *enc_values; /* tuple of the plain values that header was written for */
    ArraySlot *enc_slots; /* n_arrays: dtype and shape of each array */

    /* Decoder: the last header received and what it says. */
    PyObject *dec_head;   /* bytes or NULL */
    PyObject *dec_fields; /* dict: validated plain fields in field order */
    ArraySlot *dec_slots; /* n_arrays */
    Py_ssize_t dec_end;   /* bytes the arrays take after the header: all a frame of it holds there */

    /* Plain fields that change from message to message: only their JSON is written or parsed, and the
     * rest of the header (from ',"arrays":' on, which describes the arrays) is the remembered one. */
    PyObject *fields_start;  /* bytes: '{"schema":...,"version":...,"fields":' */
    PyObject *field_order;   /* tuple of every field name, in the model's order */
    PyObject *write_fields;  /* fields dict -> JSON bytes, as the Python header writes them */
    PyObject *read_fields;   /* JSON bytes -> value */
    PyObject *validate;      /* parsed fields -> a model of the plain fields; NULL: not for this type */
    PyObject *enc_tail;      /* bytes or NULL: the tail of enc_head, valid for enc_slots */
    PyObject *dec_tail;      /* bytes or NULL: the tail whose arrays dec_slots describe */
} Codec;

static void
clear_slots(ArraySlot *slots, Py_ssize_t n)
{
    for (Py_ssize_t i = 0; i < n; i++) {
        Py_CLEAR(slots[i].name);
        Py_CLEAR(slots[i].descr);
    }
}

static void
codec_forget_encoder(Codec *self)
{
    Py_CLEAR(self->enc_head);
    Py_CLEAR(self->enc_values);
    Py_CLEAR(self->enc_tail);
    clear_slots(self->enc_slots, self->n_arrays);
}

static void
codec_forget_decoder(Codec *self)
{
    Py_CLEAR(self->dec_head);
    Py_CLEAR(self->dec_fields);
    Py_CLEAR(self->dec_tail);
    clear_slots(self->dec_slots, self->n_arrays);
    self->dec_end = 0;
}

/* Where the tail of ``head`` begins (its last ',"arrays":'), or -1 if it does not split into the fields'
 * start, the fields and a tail. A JSON string holds no unescaped quote, so the bytes cannot come from a
 * string value; a plain field named "arrays" comes before the header's own. */
static Py_ssize_t
tail_at(Codec *self, const char *head, Py_ssize_t head_len)
{
    static const char cut[] = ",\"arrays\":";
    const Py_ssize_t cut_len = (Py_ssize_t)sizeof(cut) - 1;
    Py_ssize_t start = PyBytes_GET_SIZE(self->fields_start);
    if (head_len <= start || memcmp(head, PyBytes_AS_STRING(self->fields_start), start) != 0)
        return -1;
    for (Py_ssize_t at = head_len - cut_len; at > start; at--)
        if (head[at] == ',' && memcmp(head + at, cut, cut_len) == 0)
            return at;
    return -1;
}

static int
codec_traverse(Codec *self, visitproc visit, void *arg)
{
    Py_VISIT(self->cls);
    Py_VISIT(self->codec);
    Py_VISIT(self->enc_values);
    Py_VISIT(self->dec_fields);
    Py_VISIT(self->write_fields);
    Py_VISIT(self->read_fields);
    Py_VISIT(self->validate);
    return 0;
}

static int
codec_clear(Codec *self)
{
    Py_CLEAR(self->cls);
    Py_CLEAR(self->codec);
    Py_CLEAR(self->plain);
    Py_CLEAR(self->arrays);
    Py_CLEAR(self->field_names);
    Py_CLEAR(self->fields_start);
    Py_CLEAR(self->field_order);
    Py_CLEAR(self->write_fields);
    Py_CLEAR(self->read_fields);
    Py_CLEAR(self->validate);
    if (self->enc_slots)
        codec_forget_encoder(self);
    if (self->dec_slots)
        codec_forget_decoder(self);
    return 0;
}

static void
codec_dealloc(Codec *self)
{
    PyObject_GC_UnTrack(self);
    codec_clear(self);
    PyMem_Free(self->enc_slots);
    PyMem_Free(self->dec_slots);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static int
codec_init(Codec *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"cls", "codec", "plain", "arrays", "field_names", NULL};
    PyObject *cls, *codec, *plain, *arrays, *field_names;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "OOO!O!O", kwlist, &cls, &codec, &PyTuple_Type, &plain,
                                     &PyTuple_Type, &arrays, &field_names))
        return -1;
    if (!PyType_Check(cls)) {
        PyErr_SetString(PyExc_TypeError, "cls must be a message type");
        return -1;
    }
    if (self->enc_slots != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "Codec is initialised once");
        return -1;
    }
    self->n_arrays = PyTuple_GET_SIZE(arrays);
    self->enc_slots = PyMem_Calloc(self->n_arrays ? self->n_arrays : 1, sizeof(ArraySlot));
    self->dec_slots = PyMem_Calloc(self->n_arrays ? self->n_arrays : 1, sizeof(ArraySlot));
    if (self->enc_slots == NULL || self->dec_slots == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    self->field_names = PyFrozenSet_New(field_names);
    if (self->field_names == NULL)
        return -1;
    self->field_order = PySequence_Tuple(field_names);
    if (self->field_order == NULL)
        return -1;
    /* What the Python codec writes and checks plain fields with: the same calls, so the same bytes and
     * the same decisions. */
    self->fields_start = PyObject_GetAttrString(codec, "fields_start");
    self->write_fields = PyObject_GetAttrString(codec, "write_fields");
    self->read_fields = PyObject_GetAttrString(codec, "read_fields");
    if (self->fields_start == NULL || self->write_fields == NULL || self->read_fields == NULL)
        return -1;
    if (!PyBytes_CheckExact(self->fields_start)) {
        PyErr_SetString(PyExc_TypeError, "codec.fields_start must be bytes");
        return -1;
    }
    PyObject *validator = PyObject_CallMethod(codec, "fields_validator", NULL);
    if (validator == NULL)
        return -1;
    if (validator != Py_None) {
        self->validate = PyObject_GetAttrString(validator, "validate_python");
        if (self->validate == NULL) {
            Py_DECREF(validator);
            return -1;
        }
    }
    Py_DECREF(validator);
    self->fields_set_at = slot_offset((PyTypeObject *)cls, str_fields_set);
    self->extra_at = slot_offset((PyTypeObject *)cls, str_extra);
    self->private_at = slot_offset((PyTypeObject *)cls, str_private);
    Py_INCREF(cls);
    self->cls = cls;
    Py_INCREF(codec);
    self->codec = codec;
    Py_INCREF(plain);
    self->plain = plain;
    Py_INCREF(arrays);
    self->arrays = arrays;
    return 0;
}

/* An array the compiled encoder can copy as it is: an exact ndarray, C-contiguous, native byte order. */
static PyArrayObject *
plain_array(PyObject *values, PyObject *name)
{
    PyObject *arr = PyDict_GetItemWithError(values, name);
    if (arr == NULL || !PyArray_CheckExact(arr))
        return NULL;
    PyArrayObject *a = (PyArrayObject *)arr;
    if (!PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISNOTSWAPPED(a))
        return NULL;
    return a;
}

static int
same_value(PyObject *a, PyObject *b)
{
    /* Types first: True == 1 == 1.0, but each is written differently in the header. */
    if (Py_TYPE(a) != Py_TYPE(b))
        return 0;
    if (a == b)
        return 1;
    return PyObject_RichCompareBool(a, b, Py_EQ);
}

static int encoder_arrays_match(Codec *self, PyObject *values);

/* 1 if the message has the layout of the remembered header, 0 if not, -1 on error. */
static int
encoder_hit(Codec *self, PyObject *values)
{
    if (self->enc_head == NULL)
        return 0;
    Py_ssize_t n_plain = PyTuple_GET_SIZE(self->plain);
    for (Py_ssize_t i = 0; i < n_plain; i++) {
        PyObject *v = PyDict_GetItemWithError(values, PyTuple_GET_ITEM(self->plain, i));
        if (v == NULL)
            return PyErr_Occurred() ? -1 : 0;
        int same = same_value(v, PyTuple_GET_ITEM(self->enc_values, i));
        if (same != 1)
            return same;
    }
    return encoder_arrays_match(self, values);
}

/* 1 if the message's arrays have the dtypes and shapes of enc_slots, 0 if not, -1 on error. */
static int
encoder_arrays_match(Codec *self, PyObject *values)
{
    for (Py_ssize_t i = 0; i < self->n_arrays; i++) {
        ArraySlot *slot = &self->enc_slots[i];
        PyArrayObject *a = plain_array(values, slot->name);
        if (a == NULL)
            return PyErr_Occurred() ? -1 : 0;
        PyArray_Descr *descr = PyArray_DESCR(a);
        if (descr != slot->descr && !PyArray_EquivTypes(descr, slot->descr))
            return 0;
        if (PyArray_NDIM(a) != slot->ndim)
            return 0;
        if (memcmp(PyArray_DIMS(a), slot->dims, sizeof(npy_intp) * slot->ndim) != 0)
            return 0;
    }
    return 1;
}

/* Remember ``head`` as the header of this message's layout; 0 if the message cannot be remembered. */
static int
encoder_remember(Codec *self, PyObject *values, PyObject *head)
{
    Py_ssize_t n_plain = PyTuple_GET_SIZE(self->plain);
    codec_forget_encoder(self);
    PyObject *kept = PyTuple_New(n_plain);
    if (kept == NULL)
        return -1;
    for (Py_ssize_t i = 0; i < n_plain; i++) {
        PyObject *v = PyDict_GetItemWithError(values, PyTuple_GET_ITEM(self->plain, i));
        if (v == NULL) {
            Py_DECREF(kept);
            return PyErr_Occurred() ? -1 : 0;
        }
        Py_INCREF(v);
        PyTuple_SET_ITEM(kept, i, v);
    }
    for (Py_ssize_t i = 0; i < self->n_arrays; i++) {
        PyObject *name = PyTuple_GET_ITEM(self->arrays, i);
        PyArrayObject *a = plain_array(values, name);
        if (a == NULL) {
            Py_DECREF(kept);
            clear_slots(self->enc_slots, self->n_arrays);
            return PyErr_Occurred() ? -1 : 0;
        }
        ArraySlot *slot = &self->enc_slots[i];
        Py_INCREF(name);
        slot->name = name;
        Py_INCREF(PyArray_DESCR(a));
        slot->descr = PyArray_DESCR(a);
        slot->ndim = PyArray_NDIM(a);
        memcpy(slot->dims, PyArray_DIMS(a), sizeof(npy_intp) * slot->ndim);
    }
    self->enc_values = kept;
    Py_INCREF(head);
    self->enc_head = head;
    return 1;
}

/* Keep the tail of enc_head for messages of the same arrays and other plain values. */
static int
encoder_learn_tail(Codec *self)
{
    Py_CLEAR(self->enc_tail);
    if (self->enc_head == NULL || PyTuple_GET_SIZE(self->plain) == 0)
        return 0;
    const char *head = PyBytes_AS_STRING(self->enc_head);
    Py_ssize_t head_len = PyBytes_GET_SIZE(self->enc_head);
    Py_ssize_t at = tail_at(self, head, head_len);
    if (at < 0)
        return 0;
    self->enc_tail = PyBytes_FromStringAndSize(head + at, head_len - at);
    return self->enc_tail == NULL ? -1 : 0;
}

/* The header of a message whose arrays match enc_slots and whose plain values are new JSON scalars:
 * the fields' JSON between the fields' start and the remembered tail. NULL without an error when the
 * message needs the Python path (a value of another type, one JSON cannot write). */
static PyObject *
varying_head(Codec *self, PyObject *values)
{
    Py_ssize_t n_plain = PyTuple_GET_SIZE(self->plain);
    PyObject *fields = PyDict_New();
    if (fields == NULL)
        return NULL;
    PyObject *json = NULL, *head = NULL;
    for (Py_ssize_t i = 0; i < n_plain; i++) {
        PyObject *name = PyTuple_GET_ITEM(self->plain, i);
        PyObject *v = PyDict_GetItemWithError(values, name);
        if (v == NULL)
            goto done;
        /* The types the Python codec keys its headers by; anything else takes its path. */
        if (!(PyUnicode_CheckExact(v) || PyLong_CheckExact(v) || PyFloat_CheckExact(v) || PyBool_Check(v) ||
              v == Py_None))
            goto done;
        if (PyDict_SetItem(fields, name, v) < 0)
            goto done;
    }
    json = PyObject_CallOneArg(self->write_fields, fields);
    if (json == NULL) {
        PyErr_Clear(); /* the Python path words the error */
        goto done;
    }
    if (!PyBytes_CheckExact(json))
        goto done;
    Py_ssize_t start = PyBytes_GET_SIZE(self->fields_start), middle = PyBytes_GET_SIZE(json);
    Py_ssize_t tail = PyBytes_GET_SIZE(self->enc_tail);
    head = PyBytes_FromStringAndSize(NULL, start + middle + tail);
    if (head == NULL)
        goto done;
    char *out = PyBytes_AS_STRING(head);
    memcpy(out, PyBytes_AS_STRING(self->fields_start), start);
    memcpy(out + start, PyBytes_AS_STRING(json), middle);
    memcpy(out + start + middle, PyBytes_AS_STRING(self->enc_tail), tail);
done:
    Py_XDECREF(json);
    Py_DECREF(fields);
    return head;
}

/* The frame, in a new bytes object, or written into ``buffer`` (a bytearray) when one is given. */
static PyObject *
pack_frame(Codec *self, PyObject *values, PyObject *head, unsigned long long seq, double stamp,
           unsigned long long source, PyObject *buffer)
{
    Py_ssize_t head_len = PyBytes_GET_SIZE(head);
    Py_ssize_t total = PREFIX + head_len;
    for (Py_ssize_t i = 0; i < self->n_arrays; i++) {
        PyArrayObject *a = (PyArrayObject *)PyDict_GetItem(values, PyTuple_GET_ITEM(self->arrays, i));
        total += PyArray_NBYTES(a);
    }
    PyObject *frame;
    char *out;
    if (buffer != NULL) {
        if (PyByteArray_GET_SIZE(buffer) != total && PyByteArray_Resize(buffer, total) < 0)
            return NULL;
        Py_INCREF(buffer);
        frame = buffer;
        out = PyByteArray_AS_STRING(buffer);
    } else {
        frame = PyBytes_FromStringAndSize(NULL, total);
        if (frame == NULL)
            return NULL;
        out = PyBytes_AS_STRING(frame);
    }
    uint32_t head_len32 = (uint32_t)head_len;
    memcpy(out, MAGIC, 4);
    memcpy(out + 4, &head_len32, 4);
    memcpy(out + 8, &seq, 8);
    memcpy(out + 16, &stamp, 8);
    memcpy(out + 24, &source, 8);
    memcpy(out + PREFIX, PyBytes_AS_STRING(head), head_len);
    char *at = out + PREFIX + head_len;
    for (Py_ssize_t i = 0; i < self->n_arrays; i++) {
        PyArrayObject *a = (PyArrayObject *)PyDict_GetItem(values, PyTuple_GET_ITEM(self->arrays, i));
        Py_ssize_t nbytes = PyArray_NBYTES(a);
        if (nbytes)
            memcpy(at, PyArray_DATA(a), nbytes);
        at += nbytes;
    }
    return frame;
}

static PyObject *
python_encode(Codec *self, PyObject *msg, PyObject *seq, PyObject *stamp, PyObject *source)
{
    return PyObject_CallMethodObjArgs(self->codec, str_encode, msg, seq, stamp, source, NULL);
}

/* Encode with seq, stamp and source already as C values; their objects are built only for a fallback. */
static PyObject *
encode_values(Codec *self, PyObject *msg, PyObject *values, unsigned long long seq, double stamp,
              unsigned long long source, PyObject *buffer)
{
    PyObject *frame = NULL;
    if (isfinite(stamp)) {
        int hit = encoder_hit(self, values);
        if (hit < 0)
            goto done;
        if (hit == 0 && self->enc_tail != NULL) {
            hit = encoder_arrays_match(self, values);
            if (hit < 0)
                goto done;
            if (hit == 1) {
                /* Same arrays, new plain values: write only the fields' JSON. */
                PyObject *tail = self->enc_tail, *head = varying_head(self, values);
                hit = 0;
                if (head == NULL && PyErr_Occurred())
                    goto done;
                if (head != NULL && PyBytes_GET_SIZE(head) <= UINT32_MAX) {
                    Py_INCREF(tail);
                    hit = encoder_remember(self, values, head);
                    if (hit == 1) {
                        Py_XSETREF(self->enc_tail, tail);
                    } else {
                        Py_DECREF(tail);
                    }
                }
                Py_XDECREF(head);
                if (hit < 0)
                    goto done;
            }
        }
        if (hit == 0) {
            PyObject *head = PyObject_CallMethodOneArg(self->codec, str_head_of, msg);
            if (head == NULL)
                goto done;
            if (PyBytes_CheckExact(head) && PyBytes_GET_SIZE(head) <= UINT32_MAX)
                hit = encoder_remember(self, values, head);
            Py_DECREF(head);
            if (hit == 1 && encoder_learn_tail(self) < 0)
                hit = -1;
            if (hit < 0)
                goto done;
        }
        if (hit == 1) {
            frame = pack_frame(self, values, self->enc_head, seq, stamp, source, buffer);
            goto done;
        }
    }
    {
        PyObject *seq_obj = PyLong_FromUnsignedLongLong(seq);
        PyObject *stamp_obj = PyFloat_FromDouble(stamp);
        PyObject *source_obj = PyLong_FromUnsignedLongLong(source);
        if (seq_obj != NULL && stamp_obj != NULL && source_obj != NULL)
            frame = python_encode(self, msg, seq_obj, stamp_obj, source_obj);
        Py_XDECREF(seq_obj);
        Py_XDECREF(stamp_obj);
        Py_XDECREF(source_obj);
    }
done:
    return frame;
}

static PyObject *
codec_encode_c(Codec *self, PyObject *msg, unsigned long long seq, double stamp, unsigned long long source)
{
    PyObject *values = instance_dict(msg);
    if (values == NULL)
        return NULL;
    PyObject *frame = encode_values(self, msg, values, seq, stamp, source, NULL);
    Py_DECREF(values);
    return frame;
}

static PyObject *
codec_encode(Codec *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 3 && nargs != 4) {
        PyErr_SetString(PyExc_TypeError, "encode(msg, seq, stamp, source=0)");
        return NULL;
    }
    PyObject *msg = args[0];
    PyObject *source_obj = nargs == 4 ? args[3] : zero;
    if (Py_TYPE(msg) != (PyTypeObject *)self->cls)
        return python_encode(self, msg, args[1], args[2], source_obj);
    unsigned long long seq = PyLong_Check(args[1]) ? PyLong_AsUnsignedLongLong(args[1]) : (unsigned long long)-1;
    double stamp = PyFloat_Check(args[2]) || PyLong_Check(args[2]) ? PyFloat_AsDouble(args[2]) : NAN;
    unsigned long long source = PyLong_Check(source_obj) ? PyLong_AsUnsignedLongLong(source_obj) : 0;
    if (PyErr_Occurred() || !PyLong_Check(args[1]) || !PyLong_Check(source_obj)) {
        /* Out of range, negative or not a number: the Python path says which, in its own words. */
        PyErr_Clear();
        return python_encode(self, msg, args[1], args[2], source_obj);
    }
    if (!isfinite(stamp))
        return python_encode(self, msg, args[1], args[2], source_obj);
    return codec_encode_c(self, msg, seq, stamp, source);
}

/* Load the decoder slots from a layout's ``arrays`` ((name, dtype, shape, offset, finite) each) and
 * ``end``; 1 if loaded, 0 if the layout needs a check only the Python path does. */
static int
decoder_load(Codec *self, PyObject *arrays, PyObject *end_obj)
{
    Py_ssize_t end = PyLong_AsSsize_t(end_obj);
    if (end < 0 || !PyTuple_Check(arrays) || PyTuple_GET_SIZE(arrays) != self->n_arrays) {
        PyErr_Clear();
        return 0;
    }
    for (Py_ssize_t i = 0; i < self->n_arrays; i++) {
        PyObject *spec = PyTuple_GET_ITEM(arrays, i);
        if (!PyTuple_Check(spec) || PyTuple_GET_SIZE(spec) != 5)
            goto fail;
        PyObject *name = PyTuple_GET_ITEM(spec, 0);
        PyObject *dtype = PyTuple_GET_ITEM(spec, 1);
        PyObject *shape = PyTuple_GET_ITEM(spec, 2);
        Py_ssize_t offset = PyLong_AsSsize_t(PyTuple_GET_ITEM(spec, 3));
        int finite = PyObject_IsTrue(PyTuple_GET_ITEM(spec, 4));
        if (offset < 0 || finite < 0 || !PyArray_DescrCheck(dtype) || !PyTuple_Check(shape) ||
            PyTuple_GET_SIZE(shape) > NPY_MAXDIMS || !PyUnicode_Check(name) ||
            PyUnicode_Compare(name, PyTuple_GET_ITEM(self->arrays, i)) != 0)
            goto fail; /* the message is built in the order of the codec's array names */
        PyArray_Descr *descr = (PyArray_Descr *)dtype;
        ArraySlot *slot = &self->dec_slots[i];
        slot->ndim = (int)PyTuple_GET_SIZE(shape);
        Py_ssize_t count = 1;
        for (int d = 0; d < slot->ndim; d++) {
            slot->dims[d] = PyLong_AsSsize_t(PyTuple_GET_ITEM(shape, d));
            if (slot->dims[d] < 0)
                goto fail;
            count *= slot->dims[d];
        }
        slot->offset = offset;
        slot->nbytes = count * PyDataType_ELSIZE(descr);
        slot->finite = 0;
        if (finite) {
            int num = descr->type_num;
            if (!PyArray_ISNBO(descr->byteorder) ||
                (num != NPY_FLOAT && num != NPY_DOUBLE && num != NPY_CFLOAT && num != NPY_CDOUBLE))
                goto fail; /* half, long double, swapped: the Python path checks those */
            slot->finite = num;
        }
        Py_INCREF(name);
        slot->name = name;
        Py_INCREF(descr);
        slot->descr = descr;
    }
    self->dec_end = end;
    return 1;
fail:
    PyErr_Clear();
    clear_slots(self->dec_slots, self->n_arrays);
    return 0;
}

/* The tail of ``head`` as bytes (NULL without an error if it has none) */
static PyObject *
tail_of(Codec *self, PyObject *head)
{
    if (PyTuple_GET_SIZE(self->plain) == 0)
        return NULL;
    Py_ssize_t at = tail_at(self, PyBytes_AS_STRING(head), PyBytes_GET_SIZE(head));
    if (at < 0)
        return NULL;
    return PyBytes_FromStringAndSize(PyBytes_AS_STRING(head) + at, PyBytes_GET_SIZE(head) - at);
}

/* Take what the Python decoder learnt of ``head`` (a _Layout) into the decoder slots; 0 if it has not
 * learnt it or the layout needs a check only the Python path does. */
static int
decoder_learn(Codec *self, PyObject *head)
{
    PyObject *layouts = PyObject_GetAttr(self->codec, str_layouts);
    if (layouts == NULL)
        return -1;
    PyObject *layout = PyDict_Check(layouts) ? PyDict_GetItemWithError(layouts, head) : NULL;
    Py_XINCREF(layout);
    Py_DECREF(layouts);
    if (layout == NULL)
        return PyErr_Occurred() ? -1 : 0;
    int rc = 0;
    codec_forget_decoder(self);
    /* _Layout is a NamedTuple: (fields, arrays, end); arrays: (name, dtype, shape, offset, finite). */
    if (!PyTuple_Check(layout) || PyTuple_GET_SIZE(layout) != 3 || !PyDict_Check(PyTuple_GET_ITEM(layout, 0)))
        goto done;
    rc = decoder_load(self, PyTuple_GET_ITEM(layout, 1), PyTuple_GET_ITEM(layout, 2));
    if (rc != 1)
        goto done;
    self->dec_fields = PyTuple_GET_ITEM(layout, 0);
    Py_INCREF(self->dec_fields);
    Py_INCREF(head);
    self->dec_head = head;
    self->dec_tail = tail_of(self, head);
    if (self->dec_tail == NULL && PyErr_Occurred())
        rc = -1;
done:
    Py_DECREF(layout);
    return rc;
}

/* Take the arrays' layout the Python decoder learnt for ``tail`` (a _Shape in ``codec.shapes``) into the
 * decoder slots, with no header or fields of its own; 0 if it has not learnt it. */
static int
decoder_learn_tail(Codec *self, PyObject *tail)
{
    PyObject *shapes = PyObject_GetAttrString(self->codec, "shapes");
    if (shapes == NULL)
        return -1;
    PyObject *shape = PyDict_Check(shapes) ? PyDict_GetItemWithError(shapes, tail) : NULL;
    Py_XINCREF(shape);
    Py_DECREF(shapes);
    if (shape == NULL)
        return PyErr_Occurred() ? -1 : 0;
    int rc = 0;
    codec_forget_decoder(self);
    /* _Shape is a NamedTuple: (arrays, end). */
    if (PyTuple_Check(shape) && PyTuple_GET_SIZE(shape) == 2)
        rc = decoder_load(self, PyTuple_GET_ITEM(shape, 0), PyTuple_GET_ITEM(shape, 1));
    if (rc == 1) {
        Py_INCREF(tail);
        self->dec_tail = tail;
    }
    Py_DECREF(shape);
    return rc;
}

static int
all_finite(const char *data, Py_ssize_t nbytes, int type_num)
{
    /* Element by element through memcpy: the array may start at any byte of the frame. */
    if (type_num == NPY_FLOAT || type_num == NPY_CFLOAT) {
        for (Py_ssize_t at = 0; at + 4 <= nbytes; at += 4) {
            float v;
            memcpy(&v, data + at, 4);
            if (!isfinite(v))
                return 0;
        }
    } else {
        for (Py_ssize_t at = 0; at + 8 <= nbytes; at += 8) {
            double v;
            memcpy(&v, data + at, 8);
            if (!isfinite(v))
                return 0;
        }
    }
    return 1;
}

static PyObject *
python_decode(Codec *self, PyObject *data)
{
    return PyObject_CallMethodOneArg(self->codec, str_decode, data);
}

#define STACK_ARRAYS 8

static PyObject *
build_message(Codec *self, PyObject *fields, PyObject *data, Py_ssize_t body_start, unsigned long long seq,
              double stamp)
{
    /* The arrays first, from the decoder slots, before anything that may run the garbage collector (and
     * with it arbitrary finalisers, which could decode another header and so rewrite the slots). */
    Py_ssize_t n = self->n_arrays;
    PyObject *stack[STACK_ARRAYS];
    PyObject **arrays = n <= STACK_ARRAYS ? stack : PyMem_Calloc(n, sizeof(PyObject *));
    if (arrays == NULL)
        return PyErr_NoMemory();
    PyObject *names_tuple = self->arrays;
    Py_INCREF(fields);
    PyObject *values = NULL, *msg = NULL, *item = NULL;
    Py_ssize_t made = 0;
    char *base = PyBytes_AS_STRING(data) + body_start;
    for (; made < n; made++) {
        ArraySlot *slot = &self->dec_slots[made];
        char *at = base + slot->offset;
        /* The view starts anywhere in the frame: aligned or not, as np.ndarray would find it. Read-only,
         * as a view of bytes is. */
        int flags = (uintptr_t)at % (uintptr_t)PyDataType_ALIGNMENT(slot->descr) == 0 ? NPY_ARRAY_ALIGNED : 0;
        Py_INCREF(slot->descr); /* stolen by NewFromDescr */
        item = PyArray_NewFromDescr(&PyArray_Type, slot->descr, slot->ndim, slot->dims, NULL, at, flags, NULL);
        if (item == NULL)
            goto fail;
        Py_INCREF(data);
        if (PyArray_SetBaseObject((PyArrayObject *)item, data) < 0) {
            Py_DECREF(item);
            goto fail;
        }
        arrays[made] = item;
    }
    item = NULL;
    if ((values = PyDict_Copy(fields)) == NULL)
        goto fail;
    /* Slots are filled in the order of the array names, which the codec keeps in a tuple of its own. */
    for (Py_ssize_t i = 0; i < n; i++)
        if (PyDict_SetItem(values, PyTuple_GET_ITEM(names_tuple, i), arrays[i]) < 0)
            goto fail;
    if ((item = PyLong_FromUnsignedLongLong(seq)) == NULL || PyDict_SetItem(values, str_seq, item) < 0)
        goto fail;
    Py_CLEAR(item);
    if ((item = PyFloat_FromDouble(stamp)) == NULL || PyDict_SetItem(values, str_stamp, item) < 0)
        goto fail;
    Py_CLEAR(item);
    PyTypeObject *cls = (PyTypeObject *)self->cls;
    /* object.__new__ would first give the instance attribute storage of its own, which the dict set
     * below then replaces: allocate bare instead, unless the type has a __new__ of its own. */
    msg = cls->tp_new == PyBaseObject_Type.tp_new ? cls->tp_alloc(cls, 0) : cls->tp_new(cls, empty_tuple, NULL);
    if (msg == NULL)
        goto fail;
    /* As object.__setattr__ does: past the model's own __setattr__, straight to the slots. */
    if (PyObject_GenericSetDict(msg, values, NULL) < 0)
        goto fail;
    if ((item = PySet_New(self->field_names)) == NULL ||
        set_slot(msg, self->fields_set_at, str_fields_set, item) < 0)
        goto fail;
    Py_CLEAR(item);
    if (set_slot(msg, self->extra_at, str_extra, Py_None) < 0 ||
        set_slot(msg, self->private_at, str_private, Py_None) < 0)
        goto fail;
    goto done;
fail:
    Py_XDECREF(item);
    Py_CLEAR(msg);
done:
    for (Py_ssize_t i = 0; i < made; i++)
        Py_DECREF(arrays[i]);
    if (arrays != stack)
        PyMem_Free(arrays);
    Py_XDECREF(values);
    Py_DECREF(fields);
    return msg;
}

/* The plain fields of header ``head`` (bytes) whose tail is known but whose fields are new: parsed and
 * checked as the Python codec checks them, in a new dict in field order; the decoder slots then describe
 * its arrays. NULL without an error when the frame needs the Python path, which decides and words it. */
static PyObject *
varying_fields(Codec *self, PyObject *head)
{
    if (self->validate == NULL)
        return NULL;
    const char *raw = PyBytes_AS_STRING(head);
    Py_ssize_t head_len = PyBytes_GET_SIZE(head);
    Py_ssize_t at = tail_at(self, raw, head_len);
    if (at < 0)
        return NULL;
    int same_tail = self->dec_tail != NULL && PyBytes_GET_SIZE(self->dec_tail) == head_len - at &&
                    memcmp(PyBytes_AS_STRING(self->dec_tail), raw + at, head_len - at) == 0;
    if (!same_tail) {
        PyObject *tail = PyBytes_FromStringAndSize(raw + at, head_len - at);
        if (tail == NULL)
            return NULL;
        int learnt = decoder_learn_tail(self, tail);
        Py_DECREF(tail);
        if (learnt != 1)
            return NULL;
    }
    /* The checks below run Python, which could decode another frame of this type and so change the
     * slots: the fields are used only if the slots still describe this tail afterwards. */
    PyObject *expected = self->dec_tail;
    Py_INCREF(expected);
    PyObject *start = NULL, *parsed = NULL, *checked = NULL, *plain = NULL, *fields = NULL;
    Py_ssize_t from = PyBytes_GET_SIZE(self->fields_start);
    if ((start = PyBytes_FromStringAndSize(raw + from, at - from)) == NULL)
        goto fail;
    if ((parsed = PyObject_CallOneArg(self->read_fields, start)) == NULL)
        goto refused;
    if (!PyDict_CheckExact(parsed))
        goto done;
    if ((checked = PyObject_CallOneArg(self->validate, parsed)) == NULL)
        goto refused;
    if ((plain = PyObject_GetAttr(checked, str_dict)) == NULL)
        goto fail;
    if (!PyDict_CheckExact(plain) || self->dec_tail != expected)
        goto done;
    if ((fields = PyDict_New()) == NULL)
        goto fail;
    Py_ssize_t n = PyTuple_GET_SIZE(self->field_order);
    for (Py_ssize_t i = 0; i < n; i++)
        if (PyDict_SetItem(fields, PyTuple_GET_ITEM(self->field_order, i), Py_None) < 0)
            goto fail;
    if (PyDict_Update(fields, plain) < 0)
        goto fail;
    /* Remembered as the header last seen when its values can be shared between messages: a run of
     * frames with the same values then takes the quickest path. */
    int shareable = 1;
    PyObject *key, *value;
    Py_ssize_t pos = 0;
    while (PyDict_Next(plain, &pos, &key, &value))
        if (!(PyUnicode_CheckExact(value) || PyLong_CheckExact(value) || PyFloat_CheckExact(value) ||
              PyBool_Check(value) || value == Py_None))
            shareable = 0;
    if (shareable) {
        Py_INCREF(head);
        Py_XSETREF(self->dec_head, head);
        Py_INCREF(fields);
        Py_XSETREF(self->dec_fields, fields);
    }
    goto done;
refused:
    /* Malformed or invalid fields: the Python path says which. Anything else (no memory, an interrupt)
     * is raised. */
    if (!PyErr_ExceptionMatches(PyExc_ValueError))
        goto fail;
    PyErr_Clear();
    goto done;
fail:
    Py_CLEAR(fields);
done:
    Py_DECREF(expected);
    Py_XDECREF(start);
    Py_XDECREF(parsed);
    Py_XDECREF(checked);
    Py_XDECREF(plain);
    return fields;
}

static PyObject *
codec_decode_c(Codec *self, PyObject *data)
{
    if (!PyBytes_CheckExact(data))
        return python_decode(self, data);
    const char *raw = PyBytes_AS_STRING(data);
    Py_ssize_t size = PyBytes_GET_SIZE(data);
    if (size < PREFIX || memcmp(raw, MAGIC, 4) != 0)
        return python_decode(self, data);
    uint32_t head_len;
    unsigned long long seq;
    double stamp;
    memcpy(&head_len, raw + 4, 4);
    memcpy(&seq, raw + 8, 8);
    memcpy(&stamp, raw + 16, 8);
    Py_ssize_t body_start = PREFIX + (Py_ssize_t)head_len;
    if (body_start > size || !isfinite(stamp))
        return python_decode(self, data);
    const char *head = raw + PREFIX;
    int known = self->dec_head != NULL && PyBytes_GET_SIZE(self->dec_head) == (Py_ssize_t)head_len &&
                memcmp(PyBytes_AS_STRING(self->dec_head), head, head_len) == 0;
    PyObject *fields = NULL;
    if (!known) {
        PyObject *key = PyBytes_FromStringAndSize(head, head_len);
        if (key == NULL)
            return NULL;
        int learnt = decoder_learn(self, key);
        if (learnt == 0)
            fields = varying_fields(self, key);
        Py_DECREF(key);
        if (learnt < 0 || (fields == NULL && PyErr_Occurred()))
            return NULL;
        if (learnt == 0 && fields == NULL)
            return python_decode(self, data);
    }
    if (fields == NULL) {
        fields = self->dec_fields;
        Py_INCREF(fields);
    }
    PyObject *msg;
    /* Exactly the bytes the header declares: a padded or cut frame goes to the Python path, which says
     * which it is. */
    if (body_start + self->dec_end != size) {
        msg = python_decode(self, data);
        goto done;
    }
    for (Py_ssize_t i = 0; i < self->n_arrays; i++) {
        ArraySlot *slot = &self->dec_slots[i];
        if (slot->finite && !all_finite(raw + body_start + slot->offset, slot->nbytes, slot->finite)) {
            msg = python_decode(self, data); /* which rejects it, with the field's name */
            goto done;
        }
    }
    msg = build_message(self, fields, data, body_start, seq, stamp);
done:
    Py_DECREF(fields);
    return msg;
}

static PyObject *
codec_decode(Codec *self, PyObject *data)
{
    return codec_decode_c(self, data);
}

static PyObject *
codec_forget(Codec *self, PyObject *Py_UNUSED(ignored))
{
    codec_forget_encoder(self);
    codec_forget_decoder(self);
    Py_RETURN_NONE;
}

static PyMethodDef codec_methods[] = {
    {"encode", (PyCFunction)(void (*)(void))codec_encode, METH_FASTCALL,
     "encode(msg, seq, stamp) -> bytes: one frame, as _Codec.encode makes it"},
    {"decode", (PyCFunction)codec_decode, METH_O, "decode(data) -> message, as _Codec.decode decides"},
    {"forget", (PyCFunction)codec_forget, METH_NOARGS, "drop the remembered headers"},
    {NULL},
};

static PyTypeObject CodecType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tactile_mw._fast.Codec",
    .tp_basicsize = sizeof(Codec),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "Compiled encode and decode of one message type, backed by its Python _Codec",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)codec_init,
    .tp_dealloc = (destructor)codec_dealloc,
    .tp_traverse = (traverseproc)codec_traverse,
    .tp_clear = (inquiry)codec_clear,
    .tp_methods = codec_methods,
};

/* ------------------------------------------------------------------------------------------ Sender */

typedef struct {
    PyObject_HEAD
    Codec *codec;
    PyObject *put;         /* called with each frame */
    PyObject *refuse;      /* refuse(msg) raises the port's error for a wrong type or a closed port */
    PyObject *buffer;      /* bytearray each frame is written into, for a put that copies it; or NULL */
    char putting;          /* the buffer is in a put right now (another thread publishing): not reused */
    vectorcallfunc vectorcall;
    unsigned long long seq;
    unsigned long long source; /* the publisher's id, written into every frame */
    /* Counted here, read through PortStats.count_with: a Python int per sample would cost more. */
    unsigned long long received, delivered, published;
    char closed;
} Sender;

static int
sender_traverse(Sender *self, visitproc visit, void *arg)
{
    Py_VISIT(self->codec);
    Py_VISIT(self->put);
    Py_VISIT(self->refuse);
    Py_VISIT(self->buffer);
    return 0;
}

static int
sender_clear(Sender *self)
{
    Py_CLEAR(self->codec);
    Py_CLEAR(self->put);
    Py_CLEAR(self->refuse);
    Py_CLEAR(self->buffer);
    return 0;
}

static void
sender_dealloc(Sender *self)
{
    PyObject_GC_UnTrack(self);
    sender_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *sender_vectorcall(PyObject *, PyObject *const *, size_t, PyObject *);

static int
sender_init(Sender *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"codec", "put", "refuse", "put_copies", "source", NULL};
    PyObject *codec, *put, *refuse;
    int put_copies = 0;
    unsigned long long source = 0;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!OO|pK", kwlist, &CodecType, &codec, &put, &refuse,
                                     &put_copies, &source))
        return -1;
    self->source = source;
    /* A put that copies the frame before it returns (Zenoh's) lets one buffer serve every frame. */
    Py_CLEAR(self->buffer);
    if (put_copies && (self->buffer = PyByteArray_FromStringAndSize(NULL, 0)) == NULL)
        return -1;
    Py_INCREF(codec);
    Py_XSETREF(self->codec, (Codec *)codec);
    Py_INCREF(put);
    Py_XSETREF(self->put, put);
    Py_INCREF(refuse);
    Py_XSETREF(self->refuse, refuse);
    self->vectorcall = sender_vectorcall;
    self->seq = 0;
    return 0;
}

static double
wall_clock(void)
{
    /* What time.time() reads. */
    struct timespec ts;
    clock_gettime(CLOCK_REALTIME, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static PyObject *
sender_send(Sender *self, PyObject *msg)
{
    if (self->closed || Py_TYPE(msg) != (PyTypeObject *)self->codec->cls) {
        PyObject *r = PyObject_CallOneArg(self->refuse, msg);
        if (r == NULL)
            return NULL;
        Py_DECREF(r);
        PyErr_SetString(PyExc_RuntimeError, "refuse() returned instead of raising");
        return NULL;
    }
    /* Under the GIL: publishers on several threads never share a number. */
    unsigned long long seq = ++self->seq;
    PyObject *values = instance_dict(msg);
    if (values == NULL)
        return NULL;
    PyObject *stamp_obj = PyDict_GetItemWithError(values, str_stamp);
    double stamp = 0.0;
    if (stamp_obj != NULL && PyFloat_CheckExact(stamp_obj))
        stamp = PyFloat_AS_DOUBLE(stamp_obj);
    else if (stamp_obj != NULL) {
        stamp = PyFloat_AsDouble(stamp_obj);
        if (stamp == -1.0 && PyErr_Occurred()) {
            Py_DECREF(values);
            return NULL;
        }
    }
    if (PyErr_Occurred()) {
        Py_DECREF(values);
        return NULL;
    }
    if (stamp == 0.0)
        stamp = wall_clock(); /* msg.stamp or now() */
    int reuse = self->buffer != NULL && !self->putting;
    PyObject *frame =
        encode_values(self->codec, msg, values, seq, stamp, self->source, reuse ? self->buffer : NULL);
    Py_DECREF(values);
    if (frame == NULL)
        return NULL;
    if (reuse)
        self->putting = 1;
    PyObject *r = PyObject_CallOneArg(self->put, frame);
    if (reuse)
        self->putting = 0;
    Py_DECREF(frame);
    if (r == NULL)
        return NULL;
    Py_DECREF(r);
    self->published++;
    return PyLong_FromUnsignedLongLong(seq);
}

static PyObject *
sender_vectorcall(PyObject *callable, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    if (PyVectorcall_NARGS(nargsf) != 1 || (kwnames != NULL && PyTuple_GET_SIZE(kwnames) != 0)) {
        PyErr_SetString(PyExc_TypeError, "publish(msg) takes one message");
        return NULL;
    }
    return sender_send((Sender *)callable, args[0]);
}

static PyMemberDef sender_members[] = {
    {"closed", T_BOOL, offsetof(Sender, closed), 0, "set when the port closes: publish() then refuses"},
    {"seq", T_ULONGLONG, offsetof(Sender, seq), READONLY, "the last sequence number sent"},
    {"source", T_ULONGLONG, offsetof(Sender, source), READONLY, "the publisher id in every frame"},
    {"received", T_ULONGLONG, offsetof(Sender, received), READONLY, "always 0: a sender receives nothing"},
    {"delivered", T_ULONGLONG, offsetof(Sender, delivered), READONLY, "always 0"},
    {"published", T_ULONGLONG, offsetof(Sender, published), READONLY, "frames handed to put"},
    {NULL},
};

static PyTypeObject SenderType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tactile_mw._fast.Sender",
    .tp_basicsize = sizeof(Sender),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_vectorcall_offset = offsetof(Sender, vectorcall),
    .tp_doc = "A publisher's publish(msg): type check, sequence, stamp, encode, put, count",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)sender_init,
    .tp_dealloc = (destructor)sender_dealloc,
    .tp_traverse = (traverseproc)sender_traverse,
    .tp_clear = (inquiry)sender_clear,
    .tp_call = PyVectorcall_Call,
    .tp_members = sender_members,
};

/* -------------------------------------------------------------------------------------- SeenWindow */

/* What a port has delivered, per publisher (the frame's source): the newest seq and a bitmap of the
 * SEEN_DEPTH seqs at and below it, as IPsec's anti-replay window keeps them. A seq seen before, or too
 * far behind the newest to tell, is a duplicate. At most SEEN_SOURCES publishers are kept; a new one
 * takes the place of the one that delivered least recently. Source 0 (a frame encoded outside a port)
 * is never checked. ports.SeenWindow is the same in Python, and decides alike. */

#define SEEN_DEPTH 64
#define SEEN_SOURCES 64

enum { SEEN_NEW = 0, SEEN_BEFORE = 1, SEEN_TOO_OLD = 2 };

typedef struct {
    unsigned long long source, top, bits, used;
} SeenEntry;

typedef struct {
    PyObject_HEAD
    SeenEntry entries[SEEN_SOURCES];
    Py_ssize_t count;          /* entries in use */
    Py_ssize_t last;           /* the entry hit last: a port mostly hears one publisher */
    unsigned long long tick;   /* counts deliveries: an entry's ``used`` is the tick of its last one */
} SeenWindow;

/* The verdict on (source, seq); with ``record``, a new one is remembered. Sets *top for a report. */
static int
seen_check(SeenWindow *w, unsigned long long source, unsigned long long seq, int record,
           unsigned long long *top)
{
    *top = 0;
    if (source == 0)
        return SEEN_NEW;
    SeenEntry *e = NULL;
    if (w->count > 0 && w->entries[w->last].source == source)
        e = &w->entries[w->last];
    else
        for (Py_ssize_t i = 0; i < w->count; i++)
            if (w->entries[i].source == source) {
                e = &w->entries[i];
                w->last = i;
                break;
            }
    if (e == NULL) {
        if (!record)
            return SEEN_NEW;
        Py_ssize_t at = w->count;
        if (at == SEEN_SOURCES) {
            at = 0;
            for (Py_ssize_t i = 1; i < SEEN_SOURCES; i++)
                if (w->entries[i].used < w->entries[at].used)
                    at = i;
        } else {
            w->count++;
        }
        e = &w->entries[at];
        w->last = at;
        e->source = source;
        e->top = seq;
        e->bits = 1;
        e->used = ++w->tick;
        return SEEN_NEW;
    }
    *top = e->top;
    if (seq > e->top) {
        if (record) {
            unsigned long long ahead = seq - e->top;
            e->bits = ahead >= SEEN_DEPTH ? 1 : (e->bits << ahead) | 1;
            e->top = seq;
            e->used = ++w->tick;
        }
        return SEEN_NEW;
    }
    unsigned long long behind = e->top - seq;
    if (behind >= SEEN_DEPTH)
        return SEEN_TOO_OLD;
    if (e->bits & (1ULL << behind))
        return SEEN_BEFORE;
    if (record) {
        e->bits |= 1ULL << behind;
        e->used = ++w->tick;
    }
    return SEEN_NEW;
}

/* The frame's (source, seq); 0 if it is too short to hold them (then it is not checked here). */
static int
seen_key(PyObject *data, unsigned long long *source, unsigned long long *seq)
{
    if (!PyBytes_CheckExact(data) || PyBytes_GET_SIZE(data) < PREFIX)
        return 0;
    memcpy(seq, PyBytes_AS_STRING(data) + 8, 8);
    memcpy(source, PyBytes_AS_STRING(data) + 24, 8);
    return 1;
}

/* None for a frame not delivered before; else what DecodeError("duplicate", ...) says about it, worded as
 * ports.SeenWindow words it. */
static PyObject *
seen_verdict(SeenWindow *w, PyObject *data, int record)
{
    unsigned long long source, seq, top;
    if (!seen_key(data, &source, &seq))
        Py_RETURN_NONE;
    int verdict = seen_check(w, source, seq, record, &top);
    char text[160];
    if (verdict == SEEN_NEW)
        Py_RETURN_NONE;
    if (verdict == SEEN_BEFORE)
        snprintf(text, sizeof text, "seq %llu of publisher %016llx was delivered before", seq, source);
    else
        snprintf(text, sizeof text, "seq %llu of publisher %016llx is %d or more behind its newest, %llu",
                 seq, source, SEEN_DEPTH, top);
    return PyUnicode_FromString(text);
}

static PyObject *
seen_peek(SeenWindow *self, PyObject *data)
{
    return seen_verdict(self, data, 0);
}

static PyObject *
seen_admit(SeenWindow *self, PyObject *data)
{
    return seen_verdict(self, data, 1);
}

static PyMethodDef seen_methods[] = {
    {"peek", (PyCFunction)seen_peek, METH_O,
     "peek(frame) -> None, or why it is a duplicate; remembers nothing (a screen before buffering)"},
    {"admit", (PyCFunction)seen_admit, METH_O,
     "admit(frame) -> None, remembering it as delivered, or why it is a duplicate"},
    {NULL},
};

static PyTypeObject SeenWindowType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tactile_mw._fast.SeenWindow",
    .tp_basicsize = sizeof(SeenWindow),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The (publisher, seq) pairs a port delivered: refuses duplicates, as ports.SeenWindow",
    .tp_new = PyType_GenericNew,
    .tp_methods = seen_methods,
};

/* -------------------------------------------------------------------------------------- ArrayCheck */
/* The validator of an array field, called by pydantic for every message built: the common case (an exact
 * ndarray of the wire dtype and an accepted shape, finite where it must be) is passed through here; every
 * other value goes to the Python check (Array.check), which converts, refuses and words the error. */

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    PyArray_Descr *wire;
    PyObject *fallback;  /* validate(value, info): the Python check */
    int ndim;            /* -1: any rank */
    npy_intp dims[NPY_MAXDIMS]; /* -1: any length on that axis */
    int finite;          /* NaN and infinity refused (float and complex wire dtypes) */
} ArrayCheck;

static int
arraycheck_traverse(ArrayCheck *self, visitproc visit, void *arg)
{
    Py_VISIT(self->fallback);
    return 0;
}

static int
arraycheck_clear(ArrayCheck *self)
{
    Py_CLEAR(self->fallback);
    Py_CLEAR(self->wire);
    return 0;
}

static void
arraycheck_dealloc(ArrayCheck *self)
{
    PyObject_GC_UnTrack(self);
    arraycheck_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *arraycheck_vectorcall(PyObject *, PyObject *const *, size_t, PyObject *);

/* ArrayCheck(wire_dtype, shape or None, refuse_nonfinite, fallback) */
static int
arraycheck_init(ArrayCheck *self, PyObject *args, PyObject *kwds)
{
    PyObject *wire, *shape, *fallback;
    int finite;
    if (!PyArg_ParseTuple(args, "O!OpO:ArrayCheck", &PyArrayDescr_Type, &wire, &shape, &finite, &fallback))
        return -1;
    self->ndim = -1;
    if (shape != Py_None) {
        if (!PyTuple_Check(shape) || PyTuple_GET_SIZE(shape) > NPY_MAXDIMS) {
            PyErr_SetString(PyExc_TypeError, "ArrayCheck: shape must be a tuple of ints or None, or None");
            return -1;
        }
        self->ndim = (int)PyTuple_GET_SIZE(shape);
        for (int i = 0; i < self->ndim; i++) {
            PyObject *d = PyTuple_GET_ITEM(shape, i);
            self->dims[i] = d == Py_None ? -1 : PyLong_AsSsize_t(d);
            if (self->dims[i] == -1 && PyErr_Occurred())
                return -1;
        }
    }
    Py_INCREF(wire);
    Py_XSETREF(self->wire, (PyArray_Descr *)wire);
    Py_INCREF(fallback);
    Py_XSETREF(self->fallback, fallback);
    self->finite = finite && (PyDataType_ISFLOAT(self->wire) || PyDataType_ISCOMPLEX(self->wire));
    self->vectorcall = arraycheck_vectorcall;
    return 0;
}

static int
arraycheck_common(ArrayCheck *self, PyObject *value)
{
    if (!PyArray_CheckExact(value))
        return 0;
    PyArrayObject *a = (PyArrayObject *)value;
    PyArray_Descr *descr = PyArray_DESCR(a);
    if (descr != self->wire && !PyArray_EquivTypes(descr, self->wire))
        return 0;
    if (self->ndim >= 0) {
        if (PyArray_NDIM(a) != self->ndim)
            return 0;
        for (int i = 0; i < self->ndim; i++)
            if (self->dims[i] >= 0 && PyArray_DIM(a, i) != self->dims[i])
                return 0;
    }
    if (!self->finite || PyArray_SIZE(a) == 0)
        return 1;
    /* The element loop reads float32/float64 (and their complex pairs) only, native order, contiguous. */
    int type_num = PyArray_TYPE(a);
    if (!(type_num == NPY_FLOAT || type_num == NPY_DOUBLE || type_num == NPY_CFLOAT || type_num == NPY_CDOUBLE) ||
        !PyArray_IS_C_CONTIGUOUS(a) || !PyArray_ISNOTSWAPPED(a))
        return 0;
    return all_finite(PyArray_DATA(a), PyArray_NBYTES(a), type_num);
}

static PyObject *
arraycheck_vectorcall(PyObject *callable, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    ArrayCheck *self = (ArrayCheck *)callable;
    Py_ssize_t nargs = PyVectorcall_NARGS(nargsf);
    if (nargs >= 1 && (kwnames == NULL || PyTuple_GET_SIZE(kwnames) == 0) && arraycheck_common(self, args[0])) {
        Py_INCREF(args[0]);
        return args[0];
    }
    return PyObject_Vectorcall(self->fallback, args, nargsf, kwnames);
}

static PyTypeObject ArrayCheckType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "tactile_mw._fast.ArrayCheck",
    .tp_doc = "ArrayCheck(wire_dtype, shape, refuse_nonfinite, fallback): an array field's validator",
    .tp_basicsize = sizeof(ArrayCheck),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)arraycheck_init,
    .tp_dealloc = (destructor)arraycheck_dealloc,
    .tp_traverse = (traverseproc)arraycheck_traverse,
    .tp_clear = (inquiry)arraycheck_clear,
    .tp_call = PyVectorcall_Call,
    .tp_vectorcall_offset = offsetof(ArrayCheck, vectorcall),
};

/* ----------------------------------------------------------------------------------------- Builder */

/* Builds a message from keyword arguments all of which are already what pydantic would keep: an exact
 * int, float (finite where the type refuses NaN), bool or str for a plain field of that type, within the
 * field's bounds and among its literal values if it has them, None where the field allows it, an array its
 * field's ArrayCheck takes as it is. Pydantic's validator returns such values unchanged, so its outcome is
 * known; anything else (a value to convert or refuse, a missing required field, a name that is no field)
 * is declined, and Message.__init__ hands the whole call to pydantic, which decides and words it. */

enum { KIND_INT, KIND_FLOAT, KIND_BOOL, KIND_STR, KIND_ARRAY };

typedef struct {
    int kind;
    int nullable;
    PyObject *bounds[4]; /* >=, >, <=, < : NULL where the field has none (borrowed from `fields`) */
    PyObject *allowed;   /* a frozenset of the literal values, or NULL */
    PyObject *check;     /* an array field's ArrayCheck, or NULL */
} BuildField;

static const int bound_ops[4] = {Py_GE, Py_GT, Py_LE, Py_LT};

typedef struct {
    PyObject_HEAD
    vectorcallfunc vectorcall;
    Py_ssize_t n;
    PyObject *fields;   /* what it was made from: keeps every borrowed reference below alive */
    PyObject *names;    /* tuple of str: every field, in the model's order */
    PyObject *defaults; /* tuple: each field's default, or `required` */
    PyObject *required; /* the marker of a field without a default */
    BuildField *spec;
    int finite; /* float fields refuse NaN and infinity (allow_inf_nan=False) */
    Py_ssize_t fields_set_at, extra_at, private_at;
} Builder;

static int
builder_traverse(Builder *self, visitproc visit, void *arg)
{
    Py_VISIT(self->fields);
    Py_VISIT(self->names);
    Py_VISIT(self->defaults);
    Py_VISIT(self->required);
    return 0;
}

static int
builder_clear(Builder *self)
{
    /* The borrowed references go with `fields`: nothing may use them after this. */
    self->n = 0;
    Py_CLEAR(self->fields);
    Py_CLEAR(self->names);
    Py_CLEAR(self->defaults);
    Py_CLEAR(self->required);
    return 0;
}

static void
builder_dealloc(Builder *self)
{
    PyObject_GC_UnTrack(self);
    builder_clear(self);
    PyMem_Free(self->spec);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *builder_vectorcall(PyObject *, PyObject *const *, size_t, PyObject *);

/* One field: (name, kind, nullable, default, (ge, gt, le, lt) with None where absent, frozenset or None,
 * ArrayCheck or None). */
static int
builder_parse_field(PyObject *field, BuildField *spec, PyObject *names, PyObject *defaults, Py_ssize_t i)
{
    PyObject *name, *deflt, *bounds, *allowed, *check;
    int kind, nullable;
    if (!PyTuple_Check(field) ||
        !PyArg_ParseTuple(field, "UipOO!OO:Builder field", &name, &kind, &nullable, &deflt, &PyTuple_Type, &bounds,
                          &allowed, &check))
        return -1;
    int bad = kind < KIND_INT || kind > KIND_ARRAY || PyTuple_GET_SIZE(bounds) != 4 ||
              (allowed != Py_None && !PyFrozenSet_CheckExact(allowed)) ||
              (kind == KIND_ARRAY) != Py_IS_TYPE(check, &ArrayCheckType);
    if (bad) {
        PyErr_SetString(PyExc_ValueError, "Builder: a field of unknown kind, or an array without its ArrayCheck");
        return -1;
    }
    spec->kind = kind;
    spec->nullable = nullable;
    for (int b = 0; b < 4; b++) {
        PyObject *bound = PyTuple_GET_ITEM(bounds, b);
        spec->bounds[b] = bound == Py_None ? NULL : bound;
    }
    spec->allowed = allowed == Py_None ? NULL : allowed;
    spec->check = check == Py_None ? NULL : check;
    Py_INCREF(name);
    PyTuple_SET_ITEM(names, i, name);
    Py_INCREF(deflt);
    PyTuple_SET_ITEM(defaults, i, deflt);
    return 0;
}

/* Builder(cls, fields, required, refuse_nonfinite) */
static int
builder_init(Builder *self, PyObject *args, PyObject *kwds)
{
    PyObject *cls, *fields, *required;
    int finite;
    if (!PyArg_ParseTuple(args, "O!O!Op:Builder", &PyType_Type, &cls, &PyTuple_Type, &fields, &required, &finite))
        return -1;
    Py_ssize_t n = PyTuple_GET_SIZE(fields);
    BuildField *spec = PyMem_Calloc(n ? n : 1, sizeof(BuildField));
    PyObject *names = PyTuple_New(n), *defaults = PyTuple_New(n);
    if (spec == NULL || names == NULL || defaults == NULL) {
        if (spec == NULL)
            PyErr_NoMemory();
        goto fail;
    }
    for (Py_ssize_t i = 0; i < n; i++)
        if (builder_parse_field(PyTuple_GET_ITEM(fields, i), &spec[i], names, defaults, i) < 0)
            goto fail;
    builder_clear(self);
    PyMem_Free(self->spec);
    self->spec = spec;
    self->n = n;
    Py_INCREF(fields);
    self->fields = fields;
    self->names = names;
    self->defaults = defaults;
    Py_INCREF(required);
    self->required = required;
    self->finite = finite;
    self->fields_set_at = slot_offset((PyTypeObject *)cls, str_fields_set);
    self->extra_at = slot_offset((PyTypeObject *)cls, str_extra);
    self->private_at = slot_offset((PyTypeObject *)cls, str_private);
    self->vectorcall = builder_vectorcall;
    return 0;
fail:
    PyMem_Free(spec);
    Py_XDECREF(names);
    Py_XDECREF(defaults);
    return -1;
}

/* 1: pydantic keeps `value` as it is for this field; 0: it would convert or refuse it (or it cannot be
 * told here), never an error. */
static int
builder_takes(Builder *self, const BuildField *f, PyObject *value)
{
    if (value == Py_None)
        return f->nullable;
    int ok;
    switch (f->kind) {
    case KIND_INT:
        ok = PyLong_CheckExact(value);
        break;
    case KIND_FLOAT:
        ok = PyFloat_CheckExact(value) && (!self->finite || isfinite(PyFloat_AS_DOUBLE(value)));
        break;
    case KIND_BOOL:
        ok = PyBool_Check(value);
        break;
    case KIND_STR:
        ok = PyUnicode_CheckExact(value);
        break;
    default:
        return arraycheck_common((ArrayCheck *)f->check, value);
    }
    if (ok && f->allowed != NULL)
        ok = PySet_Contains(f->allowed, value);
    for (int b = 0; ok == 1 && b < 4; b++)
        if (f->bounds[b] != NULL)
            ok = PyObject_RichCompareBool(value, f->bounds[b], bound_ops[b]);
    if (ok < 0) {
        PyErr_Clear(); /* pydantic words it */
        return 0;
    }
    return ok;
}

/* builder(instance, data) -> True (instance filled as pydantic would) or False (nothing changed) */
static PyObject *
builder_vectorcall(PyObject *callable, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    Builder *self = (Builder *)callable;
    if (PyVectorcall_NARGS(nargsf) != 2 || (kwnames != NULL && PyTuple_GET_SIZE(kwnames) > 0) ||
        !PyDict_CheckExact(args[1])) {
        PyErr_SetString(PyExc_TypeError, "Builder(instance, data): data is a dict");
        return NULL;
    }
    PyObject *instance = args[0], *data = args[1];
    Py_ssize_t given = 0;
    PyObject *fields_set = NULL, *values = PyDict_New();
    if (values == NULL)
        return NULL;
    for (Py_ssize_t i = 0; i < self->n; i++) {
        PyObject *name = PyTuple_GET_ITEM(self->names, i);
        PyObject *value = PyDict_GetItemWithError(data, name); /* borrowed */
        if (value != NULL) {
            given++;
            if (!builder_takes(self, &self->spec[i], value))
                goto decline;
        } else if (PyErr_Occurred()) {
            goto fail;
        } else if ((value = PyTuple_GET_ITEM(self->defaults, i)) == self->required) {
            goto decline;
        }
        if (PyDict_SetItem(values, name, value) < 0)
            goto fail;
    }
    if (given != PyDict_GET_SIZE(data))
        goto decline; /* a name that is no field */
    if ((fields_set = PySet_New(data)) == NULL)
        goto fail;
    /* As pydantic's validator does with self_instance: past the model's __setattr__, to the slots. */
    if (PyObject_GenericSetDict(instance, values, NULL) < 0 ||
        set_slot(instance, self->fields_set_at, str_fields_set, fields_set) < 0 ||
        set_slot(instance, self->extra_at, str_extra, Py_None) < 0 ||
        set_slot(instance, self->private_at, str_private, Py_None) < 0)
        goto fail;
    Py_DECREF(fields_set);
    Py_DECREF(values);
    Py_RETURN_TRUE;
decline:
    Py_DECREF(values);
    Py_RETURN_FALSE;
fail:
    Py_XDECREF(fields_set);
    Py_DECREF(values);
    return NULL;
}

static PyTypeObject BuilderType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "tactile_mw._fast.Builder",
    .tp_doc = "Builder(cls, fields, required, refuse_nonfinite): builds a message from values pydantic "
              "would keep as they are; builder(instance, data) -> bool",
    .tp_basicsize = sizeof(Builder),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)builder_init,
    .tp_dealloc = (destructor)builder_dealloc,
    .tp_traverse = (traverseproc)builder_traverse,
    .tp_clear = (inquiry)builder_clear,
    .tp_call = PyVectorcall_Call,
    .tp_vectorcall_offset = offsetof(Builder, vectorcall),
};

/* ---------------------------------------------------------------------------------------- Receiver */

typedef struct {
    PyObject_HEAD
    Codec *codec;
    PyObject *callback;    /* the user's handler */
    PyObject *reject;      /* reject(DecodeError): count and log */
    PyObject *failed;      /* failed(exc): log a handler's exception */
    PyObject *decode_error;/* the DecodeError class */
    PyObject *push;        /* buffered ports: the buffer's push(bytes), for frames that pass the screen */
    PyObject *screen_start;/* bytes every frame of this type has after the prefix, as written by encode */
    PyObject *inject;      /* buffered ports: the Python inject(bytes), for every other sample */
    PyObject *key;         /* str: the port's key; a sample on any other key expression is refused */
    PyObject *key_expr;    /* the same as a zenoh.KeyExpr, or None: compared with a sample's without a str */
    PyObject *foreign;     /* foreign(key_str): count and log a sample put on another key expression */
    SeenWindow *window;    /* what this port delivered: duplicates are refused */
    vectorcallfunc vectorcall;
    unsigned long long received, delivered, published; /* inline ports only; see Sender */
    char closed;
} Receiver;

static int
receiver_traverse(Receiver *self, visitproc visit, void *arg)
{
    Py_VISIT(self->codec);
    Py_VISIT(self->callback);
    Py_VISIT(self->reject);
    Py_VISIT(self->failed);
    Py_VISIT(self->decode_error);
    Py_VISIT(self->push);
    Py_VISIT(self->inject);
    Py_VISIT(self->foreign);
    Py_VISIT(self->window);
    return 0;
}

static int
receiver_clear(Receiver *self)
{
    Py_CLEAR(self->codec);
    Py_CLEAR(self->callback);
    Py_CLEAR(self->reject);
    Py_CLEAR(self->failed);
    Py_CLEAR(self->decode_error);
    Py_CLEAR(self->push);
    Py_CLEAR(self->screen_start);
    Py_CLEAR(self->inject);
    Py_CLEAR(self->key);
    Py_CLEAR(self->key_expr);
    Py_CLEAR(self->foreign);
    Py_CLEAR(self->window);
    return 0;
}

static void
receiver_dealloc(Receiver *self)
{
    PyObject_GC_UnTrack(self);
    receiver_clear(self);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyObject *receiver_vectorcall(PyObject *, PyObject *const *, size_t, PyObject *);

static int
receiver_init(Receiver *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"codec", "callback", "reject", "failed", "decode_error", "key", "foreign",
                             "window", "key_expr", "push", "screen_start", "inject", NULL};
    PyObject *codec, *callback, *reject, *failed, *decode_error, *key, *foreign, *window;
    PyObject *key_expr = Py_None, *push = NULL, *screen_start = NULL, *inject = NULL;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "O!OOOOUOO!|OOSO", kwlist, &CodecType, &codec, &callback,
                                     &reject, &failed, &decode_error, &key, &foreign, &SeenWindowType,
                                     &window, &key_expr, &push, &screen_start, &inject))
        return -1;
    Py_XSETREF(self->key, Py_NewRef(key));
    Py_XSETREF(self->key_expr, Py_NewRef(key_expr));
    Py_XSETREF(self->foreign, Py_NewRef(foreign));
    Py_XSETREF(self->window, (SeenWindow *)Py_NewRef(window));
    if ((push == NULL) != (inject == NULL) || (push == NULL) != (screen_start == NULL)) {
        PyErr_SetString(PyExc_TypeError, "a buffered Receiver needs push, screen_start and inject together");
        return -1;
    }
    Py_XSETREF(self->push, Py_XNewRef(push));
    Py_XSETREF(self->screen_start, Py_XNewRef(screen_start));
    Py_XSETREF(self->inject, Py_XNewRef(inject));
    Py_XSETREF(self->codec, (Codec *)Py_NewRef(codec));
    Py_XSETREF(self->callback, Py_NewRef(callback));
    Py_XSETREF(self->reject, Py_NewRef(reject));
    Py_XSETREF(self->failed, Py_NewRef(failed));
    Py_XSETREF(self->decode_error, Py_NewRef(decode_error));
    self->vectorcall = receiver_vectorcall;
    return 0;
}

/* Hand the pending exception to handler(exc); 0 on success. */
static int
hand_over(PyObject *handler)
{
    PyObject *type, *exc, *tb;
    PyErr_Fetch(&type, &exc, &tb);
    PyErr_NormalizeException(&type, &exc, &tb);
    if (tb != NULL)
        PyException_SetTraceback(exc, tb);
    Py_XDECREF(type);
    Py_XDECREF(tb);
    if (exc == NULL)
        return -1;
    PyObject *r = PyObject_CallOneArg(handler, exc);
    Py_DECREF(exc);
    if (r == NULL)
        return -1;
    Py_DECREF(r);
    return 0;
}

static PyObject *
receiver_deliver(Receiver *self, PyObject *data)
{
    self->received++;
    PyObject *msg = codec_decode_c(self->codec, data);
    if (msg == NULL) {
        if (PyErr_ExceptionMatches(self->decode_error))
            return hand_over(self->reject) < 0 ? NULL : Py_NewRef(Py_None);
        return NULL;
    }
    /* A whole, valid frame: only now may it move the window, so no broken frame can shut real ones out. */
    PyObject *duplicate = seen_verdict(self->window, data, 1);
    if (duplicate != Py_None) {
        Py_DECREF(msg);
        if (duplicate == NULL)
            return NULL;
        PyObject *exc = PyObject_CallFunction(self->decode_error, "sN", "duplicate", duplicate);
        if (exc == NULL)
            return NULL;
        PyObject *r = PyObject_CallOneArg(self->reject, exc);
        Py_DECREF(exc);
        return r;
    }
    Py_DECREF(duplicate);
    self->delivered++;
    if (self->closed) {
        Py_DECREF(msg);
        Py_RETURN_NONE;
    }
    PyObject *r = PyObject_CallOneArg(self->callback, msg);
    Py_DECREF(msg);
    if (r == NULL) {
        if (PyErr_ExceptionMatches(PyExc_Exception))
            return hand_over(self->failed) < 0 ? NULL : Py_NewRef(Py_None);
        return NULL;
    }
    Py_DECREF(r);
    Py_RETURN_NONE;
}

/* Reads of a Zenoh sample's attributes and its payload's bytes, by the descriptors themselves once they
 * are known for the types Zenoh uses: what PyObject_GetAttr and a method call would find, without looking
 * them up for every sample. As CPython's own attribute caches do, a descriptor is used only while its
 * type's version tag is the one it was found under (any change to the type clears the tag). Anything
 * else (a test's stand-in for a sample) is read generically. */
typedef struct {
    PyTypeObject *type;   /* NULL until learnt */
    unsigned int tag;     /* type->tp_version_tag when ``descr`` was found */
    PyObject *descr;      /* a data descriptor of ``type``, or a method descriptor for method_of */
} Known;

static Known known_key_expr, known_payload, known_to_bytes;

static inline int
is_known(Known *known, PyObject *obj)
{
    PyTypeObject *type = Py_TYPE(obj);
    return type == known->type && PyType_HasFeature(type, Py_TPFLAGS_VALID_VERSION_TAG) &&
           type->tp_version_tag == known->tag;
}

static void
learn(Known *known, PyObject *obj, PyObject *name, int method)
{
    PyTypeObject *type = Py_TYPE(obj);
    PyObject *descr = _PyType_Lookup(type, name); /* borrowed; gives the type a valid version tag */
    if (descr == NULL || !PyType_HasFeature(type, Py_TPFLAGS_VALID_VERSION_TAG))
        return;
    if (method ? !Py_IS_TYPE(descr, &PyMethodDescr_Type)
               : Py_TYPE(descr)->tp_descr_get == NULL || Py_TYPE(descr)->tp_descr_set == NULL)
        return; /* a plain attribute, or one an instance could shadow */
    Py_INCREF(type);
    Py_INCREF(descr);
    Py_XSETREF(known->type, type);
    Py_XSETREF(known->descr, descr);
    known->tag = type->tp_version_tag;
}

static PyObject *
attr_of(Known *known, PyObject *obj, PyObject *name)
{
    if (is_known(known, obj))
        return Py_TYPE(known->descr)->tp_descr_get(known->descr, obj, (PyObject *)known->type);
    learn(known, obj, name, 0);
    return PyObject_GetAttr(obj, name);
}

static PyObject *
method_of(Known *known, PyObject *obj, PyObject *name)
{
    if (is_known(known, obj))
        return PyObject_Vectorcall(known->descr, &obj, 1, NULL);
    learn(known, obj, name, 1);
    return PyObject_CallMethodNoArgs(obj, name);
}

static PyObject *
receiver_take(Receiver *self, PyObject *sample)
{
    /* Zenoh delivers a put on any key expression that intersects ours (a wildcard such as "ns/x/ *" or
     * "ns/ **", spaces added here): only a sample put on exactly our key is ours. */
    PyObject *key_expr = attr_of(&known_key_expr, sample, str_key_expr);
    if (key_expr == NULL)
        return NULL;
    int exact;
    if (Py_IS_TYPE(key_expr, Py_TYPE(self->key_expr))) {
        /* Key expressions are canonical, so equal ones are the same string: no str needed to tell. */
        exact = PyObject_RichCompareBool(key_expr, self->key_expr, Py_EQ);
    } else {
        PyObject *key = PyObject_Str(key_expr);
        exact = key == NULL ? -1 : PyUnicode_Compare(key, self->key) == 0;
        Py_XDECREF(key);
    }
    if (exact != 1) {
        PyObject *key = exact < 0 ? NULL : PyObject_Str(key_expr);
        PyObject *r = key == NULL ? NULL : PyObject_CallOneArg(self->foreign, key);
        Py_XDECREF(key);
        Py_DECREF(key_expr);
        return r;
    }
    Py_DECREF(key_expr);
    PyObject *payload = attr_of(&known_payload, sample, str_payload);
    if (payload == NULL)
        return NULL;
    PyObject *data = method_of(&known_to_bytes, payload, str_to_bytes);
    Py_DECREF(payload);
    if (data == NULL)
        return NULL;
    PyObject *r;
    if (self->push == NULL) {
        r = receiver_deliver(self, data);
    } else {
        /* Buffered: our own frames of this type go straight to the buffer, the rest to the full screen. */
        Py_ssize_t start_len = PyBytes_GET_SIZE(self->screen_start);
        int ours = PyBytes_CheckExact(data) && PyBytes_GET_SIZE(data) >= PREFIX + start_len &&
                   memcmp(PyBytes_AS_STRING(data), MAGIC, 4) == 0 &&
                   memcmp(PyBytes_AS_STRING(data) + PREFIX, PyBytes_AS_STRING(self->screen_start), start_len) == 0;
        if (ours) {
            /* A frame delivered before takes no place in the buffer: inject() refuses and counts it. */
            unsigned long long source = 0, seq = 0, top;
            ours = !seen_key(data, &source, &seq) || seen_check(self->window, source, seq, 0, &top) == SEEN_NEW;
        }
        r = PyObject_CallOneArg(ours ? self->push : self->inject, data);
    }
    Py_DECREF(data);
    return r;
}

/* Zenoh calls a Receiver on its own receiving threads, which Python did not start. Each call takes the GIL
 * with PyGILState_Ensure and gives it back with PyGILState_Release, which creates a thread state and deletes
 * it again when its count falls to zero: per sample, that cost a stream three quarters of its rate. One more
 * Ensure, never released, on a thread's first sample keeps its thread state for the thread's life, so every
 * later sample only takes the GIL. Zenoh has a handful of such threads; sessions are closed before the
 * interpreter ends, so none calls in after it. */
static _Thread_local int thread_state_kept = 0;

static PyObject *
receiver_vectorcall(PyObject *callable, PyObject *const *args, size_t nargsf, PyObject *kwnames)
{
    if (!thread_state_kept) {
        (void)PyGILState_Ensure();
        thread_state_kept = 1;
    }
    if (PyVectorcall_NARGS(nargsf) != 1 || (kwnames != NULL && PyTuple_GET_SIZE(kwnames) != 0)) {
        PyErr_SetString(PyExc_TypeError, "a Receiver is called with one sample");
        return NULL;
    }
    return receiver_take((Receiver *)callable, args[0]);
}

static PyObject *
receiver_inject(Receiver *self, PyObject *data)
{
    if (!PyBytes_CheckExact(data)) {
        PyErr_SetString(PyExc_TypeError, "inject() takes bytes");
        return NULL;
    }
    return receiver_deliver(self, data);
}

static PyMethodDef receiver_methods[] = {
    {"inject", (PyCFunction)receiver_inject, METH_O, "deliver one raw frame as if it had arrived"},
    {NULL},
};

static PyMemberDef receiver_members[] = {
    {"closed", T_BOOL, offsetof(Receiver, closed), 0, "set when the port closes: nothing is delivered"},
    {"received", T_ULONGLONG, offsetof(Receiver, received), READONLY, "samples taken inline"},
    {"delivered", T_ULONGLONG, offsetof(Receiver, delivered), READONLY, "samples decoded inline"},
    {"published", T_ULONGLONG, offsetof(Receiver, published), READONLY, "always 0"},
    {NULL},
};

static PyTypeObject ReceiverType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tactile_mw._fast.Receiver",
    .tp_basicsize = sizeof(Receiver),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC | Py_TPFLAGS_HAVE_VECTORCALL,
    .tp_vectorcall_offset = offsetof(Receiver, vectorcall),
    .tp_doc = "A subscriber's Zenoh callback: take the bytes; inline, count, decode and deliver them",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)receiver_init,
    .tp_dealloc = (destructor)receiver_dealloc,
    .tp_traverse = (traverseproc)receiver_traverse,
    .tp_clear = (inquiry)receiver_clear,
    .tp_call = PyVectorcall_Call,
    .tp_methods = receiver_methods,
    .tp_members = receiver_members,
};

/* ------------------------------------------------------------------------------------------ Buffer */

/* A subscriber's bounded buffer of raw frames, as ports._SampleBuffer (its pure-Python twin, which
 * decides alike, except that a full Fifo's push waits there, on the thread zenoh-python runs for that
 * path): filled on Zenoh's receiving thread, drained by readers. What it changes is the cost of
 * a reader's wake-up, which is on every round trip's critical path: a reader waits on a condition
 * variable without the GIL, is woken with a futex and nothing else, and finds a frame it takes with a
 * pointer move. A threading.Condition costs a lock made per wait, Python frames on both sides and a
 * second wait for the GIL (docs/performance.md has the figures).
 *
 * Readers wait in slices of WAIT_SLICE_S, taking the GIL between them to run signal handlers: Ctrl-C
 * interrupts a read() that waits for ever, as it does a Python lock's wait. */

#include <errno.h>
#include <pthread.h>

#define WAIT_SLICE_S 0.05

typedef struct {
    PyObject_HEAD
    pthread_mutex_t mutex;
    pthread_cond_t data;      /* readers wait here for a frame or the closing */
    int ready;                /* the mutex and conditions were made */
    PyObject **items;         /* ring of ``depth`` slots */
    Py_ssize_t depth, head, count;
    char latest;              /* Latest: drop the oldest; else Fifo: a frame waits up to block_s, then goes */
    double block_s;
    /* A full Fifo's frames waiting for room, oldest first, each with its deadline: at most ``depth`` of
     * them. The pusher (Zenoh's thread) never waits itself, so no other port of the session is held up. */
    PyObject **waiting;
    double *waiting_until;
    Py_ssize_t waiting_head, waiting_count;
    unsigned long long unreported;  /* drops not yet told to on_full (counted under the mutex) */
    char closed;
    int readers;              /* threads waiting in ``data`` */
    unsigned long long received, dropped;
    PyObject *on_ready;       /* called after each frame is buffered, or None */
    PyObject *on_full;        /* on_full(): a frame was dropped (the port logs the first) */
} Buffer;

static void
deadline_in(struct timespec *ts, double seconds)
{
    clock_gettime(CLOCK_MONOTONIC, ts);
    double whole = floor(seconds);
    ts->tv_sec += (time_t)whole;
    ts->tv_nsec += (long)((seconds - whole) * 1e9);
    if (ts->tv_nsec >= 1000000000L) {
        ts->tv_sec += 1;
        ts->tv_nsec -= 1000000000L;
    }
}

static double
monotonic_s(void)
{
    struct timespec ts;
    clock_gettime(CLOCK_MONOTONIC, &ts);
    return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

static int
buffer_init(Buffer *self, PyObject *args, PyObject *kwds)
{
    static char *kwlist[] = {"depth", "latest", "block_s", "on_full", NULL};
    Py_ssize_t depth;
    int latest;
    double block_s;
    PyObject *on_full;
    if (!PyArg_ParseTupleAndKeywords(args, kwds, "npdO", kwlist, &depth, &latest, &block_s, &on_full))
        return -1;
    if (self->ready || self->items != NULL) {
        PyErr_SetString(PyExc_RuntimeError, "a Buffer is initialised once");
        return -1;
    }
    if (depth < 1) {
        PyErr_SetString(PyExc_ValueError, "a Buffer needs depth >= 1");
        return -1;
    }
    if ((self->items = PyMem_Calloc((size_t)depth, sizeof(PyObject *))) == NULL ||
        (self->waiting = PyMem_Calloc((size_t)depth, sizeof(PyObject *))) == NULL ||
        (self->waiting_until = PyMem_Calloc((size_t)depth, sizeof(double))) == NULL) {
        PyErr_NoMemory();
        return -1;
    }
    pthread_condattr_t attr;
    pthread_condattr_init(&attr);
    pthread_condattr_setclock(&attr, CLOCK_MONOTONIC);
    if (pthread_mutex_init(&self->mutex, NULL) != 0 || pthread_cond_init(&self->data, &attr) != 0) {
        pthread_condattr_destroy(&attr);
        PyErr_SetString(PyExc_OSError, "cannot make the buffer's mutex and conditions");
        return -1;
    }
    pthread_condattr_destroy(&attr);
    self->ready = 1;
    self->depth = depth;
    self->latest = (char)latest;
    self->block_s = block_s;
    Py_XSETREF(self->on_full, Py_NewRef(on_full));
    Py_XSETREF(self->on_ready, Py_NewRef(Py_None));
    return 0;
}

static int
buffer_traverse(Buffer *self, visitproc visit, void *arg)
{
    /* The frames are bytes, which hold no references: only the callbacks can close a cycle. */
    Py_VISIT(self->on_ready);
    Py_VISIT(self->on_full);
    return 0;
}

static int
buffer_clear(Buffer *self)
{
    Py_CLEAR(self->on_ready);
    Py_CLEAR(self->on_full);
    return 0;
}

static void
buffer_dealloc(Buffer *self)
{
    PyObject_GC_UnTrack(self);
    buffer_clear(self);
    /* No thread waits in a buffer being freed: each waiter holds a reference to it. */
    if (self->items != NULL) {
        for (Py_ssize_t i = 0; i < self->count; i++)
            Py_DECREF(self->items[(self->head + i) % self->depth]);
        PyMem_Free(self->items);
    }
    if (self->waiting != NULL) {
        for (Py_ssize_t i = 0; i < self->waiting_count; i++)
            Py_DECREF(self->waiting[(self->waiting_head + i) % self->depth]);
        PyMem_Free(self->waiting);
    }
    PyMem_Free(self->waiting_until);
    if (self->ready) {
        pthread_mutex_destroy(&self->mutex);
        pthread_cond_destroy(&self->data);
    }
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* With the mutex and the GIL held: drop the waiting frames whose time is up. Releasing a bytes object runs
 * no Python code and never lets go of the GIL, so it may happen under the mutex. */
static void
expire_waiting(Buffer *self, double now)
{
    while (self->waiting_count > 0 && self->waiting_until[self->waiting_head] <= now) {
        Py_DECREF(self->waiting[self->waiting_head]);
        self->waiting[self->waiting_head] = NULL;
        self->waiting_head = (self->waiting_head + 1) % self->depth;
        self->waiting_count--;
        self->dropped++;
        self->unreported++;
    }
}

/* With the mutex and the GIL held: the oldest frame, taken out (its reference passes to the caller); the
 * oldest waiting frame still in time takes the place it leaves. */
static PyObject *
take_oldest(Buffer *self)
{
    PyObject *item = self->items[self->head];
    self->items[self->head] = NULL;
    self->head = (self->head + 1) % self->depth;
    self->count--;
    if (self->waiting_count > 0) {
        expire_waiting(self, monotonic_s());
        if (self->waiting_count > 0) {
            self->items[(self->head + self->count) % self->depth] = self->waiting[self->waiting_head];
            self->count++;
            self->waiting[self->waiting_head] = NULL;
            self->waiting_head = (self->waiting_head + 1) % self->depth;
            self->waiting_count--;
        }
    }
    return item;
}

static int
buffer_check(Buffer *self)
{
    if (!self->ready) {
        PyErr_SetString(PyExc_RuntimeError, "Buffer.__init__ was not called");
        return -1;
    }
    return 0;
}

/* With the mutex held: buffer ``item`` (its reference passes to the buffer) or, full, drop the oldest
 * (Latest, returned in *evicted) or the new one (Fifo: 1 returned, the caller keeps its reference). */
static int
place(Buffer *self, PyObject *item, PyObject **evicted, int *wake)
{
    if (self->count >= self->depth && self->latest) {
        *evicted = take_oldest(self);
        self->dropped++;
    }
    if (self->count >= self->depth) {
        self->dropped++;
        return 1;
    }
    self->items[(self->head + self->count) % self->depth] = item;
    self->count++;
    *wake = self->readers > 0;
    return 0;
}

/* Tell on_full of the drops counted since the last time (once: the port logs the first and counts all). */
static int
report_drops(Buffer *self, unsigned long long drops)
{
    if (drops == 0 || self->on_full == NULL || self->on_full == Py_None)
        return 0;
    PyObject *r = PyObject_CallNoArgs(self->on_full);
    if (r == NULL)
        return -1;
    Py_DECREF(r);
    return 0;
}

/* push(frame): buffer one frame; never waits and never raises for a full buffer. Latest drops the oldest.
 * A full Fifo keeps the frame waiting for room, in order, for up to block_s (at most ``depth`` of them);
 * a reader's pop lets the oldest in, and one whose time is up is dropped. With block_s 0, or ``depth``
 * frames waiting already, the new one is dropped at once. Rule that keeps this free of deadlocks: no
 * thread waits for the GIL while it holds the mutex. */
static PyObject *
buffer_push(Buffer *self, PyObject *item)
{
    if (buffer_check(self) < 0)
        return NULL;
    PyObject *evicted = NULL;
    int dropped = 0, wake = 0, waits = 0;
    Py_INCREF(item);
    pthread_mutex_lock(&self->mutex);
    self->received++;
    if (self->count >= self->depth && !self->latest && !self->closed && self->block_s > 0) {
        double now = monotonic_s();
        expire_waiting(self, now);
        if (self->waiting_count < self->depth) {
            Py_ssize_t at = (self->waiting_head + self->waiting_count) % self->depth;
            self->waiting[at] = item;
            self->waiting_until[at] = now + self->block_s;
            self->waiting_count++;
            waits = 1;
        } else {
            self->dropped++;
            dropped = 1;
        }
    } else {
        dropped = place(self, item, &evicted, &wake);
    }
    unsigned long long drops = self->unreported + (unsigned long long)dropped;
    self->unreported = 0;
    pthread_mutex_unlock(&self->mutex);
    if (wake) {
        /* The GIL is let go of while the reader is woken: it may take it before this thread is back.
         * Woken after the mutex is let go of, the reader does not wake only to wait for it again. No
         * wake-up is lost: a reader looks at the count under the mutex, so one that did not see the new
         * frame was already waiting when it was placed. */
        Py_BEGIN_ALLOW_THREADS
        pthread_cond_broadcast(&self->data);
        Py_END_ALLOW_THREADS
    }
    Py_XDECREF(evicted);
    if (dropped)
        Py_DECREF(item);
    /* Latest's evicted oldest is counted, not reported (place() keeps the new frame): its normal course. */
    if (report_drops(self, drops) < 0)
        return NULL;
    if (!dropped && !waits && self->on_ready != NULL && self->on_ready != Py_None) {
        PyObject *r = PyObject_CallNoArgs(self->on_ready);
        if (r == NULL)
            return NULL;
        Py_DECREF(r);
    }
    Py_RETURN_NONE;
}

/* Wait, without the GIL, until a frame is there, the buffer closes, ``deadline`` (monotonic seconds; < 0:
 * none) passes or one slice ends; the caller looks again, with the GIL. */
static void
wait_any(Buffer *self, double deadline)
{
    Py_BEGIN_ALLOW_THREADS
    pthread_mutex_lock(&self->mutex);
    double left = deadline < 0 ? WAIT_SLICE_S : deadline - monotonic_s();
    if (left > WAIT_SLICE_S)
        left = WAIT_SLICE_S;
    if (self->count == 0 && !self->closed && left > 0) {
        struct timespec until;
        deadline_in(&until, left);
        self->readers++;
        while (self->count == 0 && !self->closed)
            if (pthread_cond_timedwait(&self->data, &self->mutex, &until) == ETIMEDOUT)
                break;
        self->readers--;
    }
    pthread_mutex_unlock(&self->mutex);
    Py_END_ALLOW_THREADS
}

/* pop(timeout) -> the oldest frame, waiting up to timeout seconds (None: for ever, 0: not at all); None. */
static PyObject *
buffer_pop(Buffer *self, PyObject *timeout_obj)
{
    if (buffer_check(self) < 0)
        return NULL;
    double timeout = -1.0;
    if (timeout_obj != Py_None) {
        timeout = PyFloat_AsDouble(timeout_obj);
        if (timeout == -1.0 && PyErr_Occurred())
            return NULL;
        if (timeout < 0)
            timeout = 0;
    }
    double deadline = timeout < 0 ? -1.0 : monotonic_s() + timeout;
    for (int first = 1;; first = 0) {
        if (!first && PyErr_CheckSignals() < 0)
            return NULL;
        pthread_mutex_lock(&self->mutex);
        PyObject *item = self->count > 0 ? take_oldest(self) : NULL;
        int over = item == NULL && (self->closed || timeout == 0 || (deadline >= 0 && monotonic_s() >= deadline));
        unsigned long long drops = self->unreported;
        self->unreported = 0;
        pthread_mutex_unlock(&self->mutex);
        if (report_drops(self, drops) < 0) {
            Py_XDECREF(item);
            return NULL;
        }
        if (item != NULL)
            return item;
        if (over)
            Py_RETURN_NONE;
        wait_any(self, deadline);
    }
}

/* pop_all() -> every buffered frame, oldest first, waiting for at least one (or the closing). */
static PyObject *
buffer_pop_all(Buffer *self, PyObject *Py_UNUSED(ignored))
{
    if (buffer_check(self) < 0)
        return NULL;
    /* Frames move to a C array under the mutex and into a list after it: making a list may run the GC,
     * and with it code that could let go of the GIL. */
    /* The ring and the frames waiting to enter it: at most twice its depth. */
    PyObject **taken = PyMem_Malloc(2 * (size_t)self->depth * sizeof(PyObject *));
    if (taken == NULL)
        return PyErr_NoMemory();
    for (int first = 1;; first = 0) {
        if (!first && PyErr_CheckSignals() < 0) {
            PyMem_Free(taken);
            return NULL;
        }
        Py_ssize_t n = 0;
        pthread_mutex_lock(&self->mutex);
        while (self->count > 0)
            taken[n++] = take_oldest(self);
        int closed = self->closed;
        unsigned long long drops = self->unreported;
        self->unreported = 0;
        pthread_mutex_unlock(&self->mutex);
        if (report_drops(self, drops) < 0) {
            for (Py_ssize_t i = 0; i < n; i++)
                Py_DECREF(taken[i]);
            PyMem_Free(taken);
            return NULL;
        }
        if (n > 0 || closed) {
            PyObject *items = PyList_New(n);
            for (Py_ssize_t i = 0; i < n; i++) {
                if (items != NULL)
                    PyList_SET_ITEM(items, i, taken[i]);
                else
                    Py_DECREF(taken[i]);
            }
            PyMem_Free(taken);
            return items;
        }
        wait_any(self, -1.0);
    }
}

static PyObject *
buffer_close(Buffer *self, PyObject *Py_UNUSED(ignored))
{
    if (buffer_check(self) < 0)
        return NULL;
    pthread_mutex_lock(&self->mutex);
    self->closed = 1;
    pthread_cond_broadcast(&self->data);
    pthread_mutex_unlock(&self->mutex);
    Py_RETURN_NONE;
}

static Py_ssize_t
buffer_len(Buffer *self)
{
    if (!self->ready)
        return 0;
    pthread_mutex_lock(&self->mutex);
    Py_ssize_t n = self->count + self->waiting_count;
    pthread_mutex_unlock(&self->mutex);
    return n;
}

static PyObject *
buffer_zero(Buffer *self, void *Py_UNUSED(closure))
{
    return PyLong_FromLong(0);
}

static PyMethodDef buffer_methods[] = {
    {"push", (PyCFunction)buffer_push, METH_O, "push(frame): buffer it (a full Fifo waits block_s)"},
    {"pop", (PyCFunction)buffer_pop, METH_O, "pop(timeout) -> the oldest frame, or None"},
    {"pop_all", (PyCFunction)buffer_pop_all, METH_NOARGS, "pop_all() -> every frame, waiting for one"},
    {"close", (PyCFunction)buffer_close, METH_NOARGS, "wake every waiter; nothing waits from now on"},
    {NULL},
};

static PyMemberDef buffer_members[] = {
    {"on_ready", T_OBJECT, offsetof(Buffer, on_ready), 0, "called after each frame is buffered, or None"},
    {"received", T_ULONGLONG, offsetof(Buffer, received), READONLY, "frames pushed"},
    {"dropped", T_ULONGLONG, offsetof(Buffer, dropped), READONLY, "frames dropped (oldest, or a full Fifo's)"},
    {NULL},
};

static PyGetSetDef buffer_getset[] = {
    {"delivered", (getter)buffer_zero, NULL, "always 0: the subscriber counts deliveries", NULL},
    {"published", (getter)buffer_zero, NULL, "always 0", NULL},
    {NULL},
};

static PySequenceMethods buffer_as_sequence = {
    .sq_length = (lenfunc)buffer_len,
};

static PyTypeObject BufferType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tactile_mw._fast.Buffer",
    .tp_basicsize = sizeof(Buffer),
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_HAVE_GC,
    .tp_doc = "A subscriber's bounded frame buffer whose readers wait without the GIL",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)buffer_init,
    .tp_dealloc = (destructor)buffer_dealloc,
    .tp_traverse = (traverseproc)buffer_traverse,
    .tp_clear = (inquiry)buffer_clear,
    .tp_methods = buffer_methods,
    .tp_members = buffer_members,
    .tp_getset = buffer_getset,
    .tp_as_sequence = &buffer_as_sequence,
};

/* ------------------------------------------------------------------------------------------ module */

static struct PyModuleDef fast_module = {
    PyModuleDef_HEAD_INIT,
    .m_name = "tactile_mw._fast",
    .m_doc = "Compiled hot path of tactile-mw ports; tactile_mw runs without it, only slower.",
    .m_size = -1,
};

#define INTERN(var, text)                                                                                   \
    if ((var = PyUnicode_InternFromString(text)) == NULL)                                                  \
        return NULL;

PyMODINIT_FUNC
PyInit__fast(void)
{
    import_array();
    INTERN(str_dict, "__dict__");
    INTERN(str_fields_set, "__pydantic_fields_set__");
    INTERN(str_extra, "__pydantic_extra__");
    INTERN(str_private, "__pydantic_private__");
    INTERN(str_layouts, "layouts");
    INTERN(str_head_of, "head_of");
    INTERN(str_encode, "encode");
    INTERN(str_decode, "decode");
    INTERN(str_seq, "seq");
    INTERN(str_stamp, "stamp");
    INTERN(str_payload, "payload");
    INTERN(str_to_bytes, "to_bytes");
    INTERN(str_key_expr, "key_expr");
    if ((empty_tuple = PyTuple_New(0)) == NULL || (zero = PyLong_FromLong(0)) == NULL)
        return NULL;
    if (PyType_Ready(&CodecType) < 0 || PyType_Ready(&SenderType) < 0 || PyType_Ready(&ReceiverType) < 0 ||
        PyType_Ready(&SeenWindowType) < 0 ||
        PyType_Ready(&BufferType) < 0 || PyType_Ready(&ArrayCheckType) < 0 || PyType_Ready(&BuilderType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&fast_module);
    if (m == NULL)
        return NULL;
    if (PyModule_AddObjectRef(m, "Codec", (PyObject *)&CodecType) < 0 ||
        PyModule_AddObjectRef(m, "Sender", (PyObject *)&SenderType) < 0 ||
        PyModule_AddObjectRef(m, "Receiver", (PyObject *)&ReceiverType) < 0 ||
        PyModule_AddObjectRef(m, "SeenWindow", (PyObject *)&SeenWindowType) < 0 ||
        PyModule_AddObjectRef(m, "Buffer", (PyObject *)&BufferType) < 0 ||
        PyModule_AddObjectRef(m, "ArrayCheck", (PyObject *)&ArrayCheckType) < 0 ||
        PyModule_AddObjectRef(m, "Builder", (PyObject *)&BuilderType) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
