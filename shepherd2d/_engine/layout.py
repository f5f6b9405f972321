"""The layouts of Chipmunk's private structs that the snapshot kernels read and write, and
the columns of the arrays a captured state is packed into.

**The one place where the engine's memory layout is written down.**  ``CDEF`` declares the
structs of pymunk's bundled Chipmunk (Munk2D) as the debug information of its
``_chipmunk`` binary gives them: a tree keeps its leaves in an array too, each leaf two
lists of pairs (as side a and as side b), each inner node the body its leaves share; a
hash set keeps a list of its active bins.  Only the fields up to the last one the kernels
touch are declared, in the binary's order, so every offset below is what cffi computes
from them.  ``python -m shepherd2d._engine --check`` compares every declared field's
offset and size with the installed binary's DWARF (:mod:`.layout_check`), and
:data:`STRUCT_NAMES` maps each declaration to the binary's name; a pymunk release is added
to :data:`.support.PYMUNK_SUPPORT` only when that check passes (the upgrade checklist is
in docs/design.md).

The offsets are module constants, so that the compiled kernels fold them in.
"""

from __future__ import annotations

import cffi
import numpy as np

CDEF = """
typedef struct { double x, y; } Vect;
typedef struct { double l, b, r, t; } BB;
typedef struct { double a, b, c, d, tx, ty; } Transform;
typedef struct { int num, max; void **arr; } Array;
typedef struct { void *klass; void *bbfunc; void *staticIndex; void *dynamicIndex; } SpatialIndex;
typedef struct Bin {
    void *elt; uintptr_t hash; struct Bin *next; struct Bin *activePrev, *activeNext;
} Bin;
typedef struct {
    unsigned int entries, size; void *eql; void *default_value;
    Bin **table; Bin *pooledBins; Bin *activeBins; Array *allocatedBuffers;
} HashSet;
typedef struct Node Node;
typedef struct Pair Pair;
typedef struct { Pair *prev; Node *leaf; Pair *next; } Thread;
struct Pair { Thread a, b; uint32_t id; };
struct Node {
    void *obj; BB bb; Node *parent;
    union {
        struct { Node *a, *b; const void *owner; } children;
        struct { unsigned int stamp; int arrayIndex; Pair *pairs, *ownedPairs; } leaf;
    } node;
};
typedef struct {
    SpatialIndex spatialIndex; void *velocityFunc; HashSet *leaves; Array *leafArray;
    Node *root; Node *pooledNodes; Pair *pooledPairs; Array *allocatedBuffers;
    unsigned int stamp; void *ownerKey; void *queryKey;
    unsigned char cacheOwnerQueries, ownersActive;
} BBTree;
typedef struct {
    int iterations; Vect gravity; double damping; double idleSpeedThreshold;
    double sleepTimeThreshold; double collisionSlop; double collisionBias;
    unsigned int collisionPersistence; void *userData; unsigned int stamp; double curr_dt;
    Array *dynamicBodies; Array *staticBodies; Array *rousedBodies; Array *sleepingComponents;
    uintptr_t shapeIDCounter; SpatialIndex *staticShapes; SpatialIndex *dynamicShapes;
    Array *constraints; Array *arbiters; void *contactBuffersHead; HashSet *cachedArbiters;
    Array *pooledArbiters; Array *allocatedBuffers; int locked; HashSet *collisionHandlers;
} Space;
typedef struct {
    void *velocity_func; void *position_func; double m, m_inv, i, i_inv;
    Vect cog, p, v, f; double a, w, t; Transform transform; void *userData;
    Vect v_bias; double w_bias; void *space; void *shapeList; void *arbiterList;
    void *constraintList; struct { void *root; void *next; double idleTime; } sleeping;
} Body;
typedef struct Arbiter Arbiter;
typedef struct { Arbiter *next, *prev; } ArbiterThread;
typedef struct {
    Vect r1, r2; double nMass, tMass, bounce, jnAcc, jtAcc, jBias, bias; uintptr_t hash;
} Contact;
struct Arbiter {
    double e, u; Vect surface_vr; void *data; void *a, *b; Body *body_a, *body_b;
    ArbiterThread thread_a, thread_b; int count; Contact *contacts; Vect n;
    void *handlerAB, *handlerBA, *handlerA, *handlerB;
    unsigned char swapped; unsigned int stamp; int state; unsigned char processCollision;
};
"""
FFI = cffi.FFI()
FFI.cdef(CDEF)

STRUCT_NAMES: dict[str, str] = {
    "Vect": "cpVect",
    "BB": "cpBB",
    "Transform": "cpTransform",
    "Array": "cpArray",
    "SpatialIndex": "cpSpatialIndex",
    "Bin": "cpHashSetBin",
    "HashSet": "cpHashSet",
    "Thread": "Thread",
    "struct Pair": "Pair",
    "struct Node": "Node",
    "BBTree": "cpBBTree",
    "Space": "cpSpace",
    "Body": "cpBody",
    "ArbiterThread": "cpArbiterThread",
    "Contact": "cpContact",
    "struct Arbiter": "cpArbiter",
}
"""Each declaration of :data:`CDEF` (as cffi names it) and the struct (or typedef) of the
same layout in Chipmunk's sources, as the binary's debug information names it."""


def offset(struct: str, field: str) -> int:
    """Byte offset of ``field`` in the declared ``struct``."""
    return int(FFI.offsetof(struct, field))


_off = offset


SP_STAMP = _off("Space", "stamp")
SP_CURR_DT = _off("Space", "curr_dt")
SP_STATIC_SHAPES = _off("Space", "staticShapes")
SP_DYNAMIC_SHAPES = _off("Space", "dynamicShapes")
SP_ARBITERS = _off("Space", "arbiters")
SP_CACHED = _off("Space", "cachedArbiters")
SP_POOLED_ARBITERS = _off("Space", "pooledArbiters")
SP_LOCKED = _off("Space", "locked")
SP_BUFFERS = _off("Space", "allocatedBuffers")
SP_SLEEP = _off("Space", "sleepTimeThreshold")
SP_HANDLERS = _off("Space", "collisionHandlers")
INFINITY_WORD = int(np.array([np.inf]).view(np.int64)[0])
AR_NUM = _off("Array", "num")
AR_MAX = _off("Array", "max")
AR_ARR = _off("Array", "arr")
HS_ENTRIES = _off("HashSet", "entries")
HS_SIZE = _off("HashSet", "size")
HS_TABLE = _off("HashSet", "table")
HS_POOLED = _off("HashSet", "pooledBins")
HS_BUFFERS = _off("HashSet", "allocatedBuffers")
HS_ACTIVE = _off("HashSet", "activeBins")
BIN_ELT = _off("Bin", "elt")
BIN_HASH = _off("Bin", "hash")
BIN_NEXT = _off("Bin", "next")
BIN_ACTIVE_PREV = _off("Bin", "activePrev")
BIN_ACTIVE_NEXT = _off("Bin", "activeNext")
BIN_SIZE = int(FFI.sizeof("Bin"))
TR_LEAVES = _off("BBTree", "leaves")
TR_ARRAY = _off("BBTree", "leafArray")
TR_ROOT = _off("BBTree", "root")
TR_POOLED_PAIRS = _off("BBTree", "pooledPairs")
TR_STAMP = _off("BBTree", "stamp")
TR_BUFFERS = _off("BBTree", "allocatedBuffers")
TR_FLAGS = _off("BBTree", "cacheOwnerQueries")  # cacheOwnerQueries, ownersActive: 2 bytes
ND_OBJ = _off("struct Node", "obj")
ND_BB = _off("struct Node", "bb")
ND_PARENT = _off("struct Node", "parent")
ND_A = _off("struct Node", "node")  # inner: child A; leaf: stamp, then its place in leafArray
ND_B = ND_A + 8  # inner: child B; leaf: ``pairs``, the pairs it is side a of
ND_PAIRS_B = ND_A + 16  # leaf: ``ownedPairs``, the pairs it is side b of; inner: ``owner``,
# the body all its leaves belong to (the static body in the static tree), else NULL
PR_A = _off("struct Pair", "a")
PR_B = _off("struct Pair", "b")
TH_PREV = _off("Thread", "prev")
TH_LEAF = _off("Thread", "leaf")
TH_NEXT = _off("Thread", "next")
PR_ID = _off("struct Pair", "id")
PAIR_SIZE = int(FFI.sizeof("struct Pair"))
BD_STATE = _off("Body", "p")  # p, v, f, a, w, t, transform: 15 words
BD_STATE_WORDS = (_off("Body", "userData") - BD_STATE) // 8
BD_BIAS = _off("Body", "v_bias")  # v_bias, w_bias: 3 words
BD_ARBITERS = _off("Body", "arbiterList")
AB_E = _off("struct Arbiter", "e")  # e, u, surface_vr: 4 words
AB_DATA = _off("struct Arbiter", "data")
AB_A = _off("struct Arbiter", "a")
AB_B = _off("struct Arbiter", "b")
AB_BODY_A = _off("struct Arbiter", "body_a")
AB_BODY_B = _off("struct Arbiter", "body_b")
AB_THREADS = _off("struct Arbiter", "thread_a")  # thread_a, thread_b: 4 words
AB_COUNT = _off("struct Arbiter", "count")
AB_CONTACTS = _off("struct Arbiter", "contacts")
AB_N = _off("struct Arbiter", "n")  # 2 words
AB_HANDLERS = _off("struct Arbiter", "handlerAB")  # 4 words
AB_SWAPPED = _off("struct Arbiter", "swapped")
AB_STAMP = _off("struct Arbiter", "stamp")
AB_STATE = _off("struct Arbiter", "state")
AB_PROCESS = _off("struct Arbiter", "processCollision")
CONTACT_WORDS = int(FFI.sizeof("Contact")) // 8
ARBITER_SIZE = int(FFI.sizeof("struct Arbiter"))
HASH_COEF = np.uint64(3344921057)
"""Chipmunk's ``CP_HASH_COEF_A``: a pair of shapes is cached under a*C ^ b*C."""
"""Chipmunk's ``CP_HASH_COEF_A``: a pair of shapes is cached under a*C ^ b*C."""

# ---------------------------------------------------------------------- the packed state
# A captured state (:class:`.state.EngineState`) is one int64 array: a header, then the
# sections, one after the other.  Every word is a raw copy of an engine word (a double's
# bits, a stamp, an id) or an index into the episode's shape table, node list, pair list
# or contact rows; the names below are its columns.

HEADER = 8
"""Words before the sections: [FORMAT, bodies, nodes, pairs, arbiters, contacts, 0, 0]."""
FORMAT = 1
"""The header's first word: the packing's version."""
H_FORMAT, H_BODIES, H_NODES, H_PAIRS, H_ARBITERS, H_CONTACTS = range(6)

N_SCALARS = 11
"""The scalars section, its columns:"""
(
    SC_SPACE_STAMP,  # the space's time stamp
    SC_CURR_DT,  # the last sub-step's length (bits of a double)
    SC_DYN_STAMP,  # the dynamic tree's stamp
    SC_STATIC_STAMP,  # the static tree's stamp
    SC_DYN_ROOT,  # the dynamic tree's root (node index, -1: empty)
    SC_STATIC_ROOT,  # the static tree's root
    SC_DYN_NODES,  # how many of the nodes are the dynamic tree's (they come first)
    SC_WHOLE,  # 1: the space read back whole
    SC_SOLVED,  # arbiters in the last sub-step's solved list
    SC_DYN_FLAGS,  # the dynamic tree's cacheOwnerQueries | ownersActive << 8
    SC_STATIC_FLAGS,  # the static tree's
) = range(N_SCALARS)

BODY_WORDS = BD_STATE_WORDS + 3
"""Per body: p, v, f, a, w, t, transform (``BD_STATE_WORDS`` words), then v_bias, w_bias."""
BODY_BIAS = BD_STATE_WORDS
"""The column of v_bias.x in a body's row."""

NODE_COLUMNS = 8
"""Per tree node (the dynamic tree's, then the static tree's, depth first):"""
(
    NODE_SHAPE,  # its shape's index in the shape table (-1: an inner node; -2: a shape the
    # table does not hold)
    NODE_PARENT,  # the parent node (-1: the root)
    NODE_A,  # inner nodes: child A
    NODE_B,  # inner nodes: child B
    NODE_STAMP,  # leaves: the stamp
    NODE_TREE,  # 0 dynamic, 1 static
    NODE_PLACE,  # leaves: the place in the tree's leaf array
    NODE_SHARED,  # inner nodes: the body all its leaves belong to (-1: none; B: the static
    # body, else that dynamic body)
) = range(NODE_COLUMNS)
BOX_COLUMNS = 4
"""Per node its bounding box l, b, r, t (bits of doubles)."""

PAIR_COLUMNS = 3
"""Per pair the broad phase caches (numbered along the leaves' a-lists):"""
PAIR_LEAF_A, PAIR_LEAF_B, PAIR_ID = range(PAIR_COLUMNS)
# Each leaf's a-list and b-list follow as two CSR arrays of n + 1 starts, then the items.

ARBITER_COLUMNS = 9
"""Per cached arbiter (in shape-pair order):"""
(
    ARB_SHAPE_A,
    ARB_SHAPE_B,
    ARB_COUNT,  # its contacts
    ARB_SWAPPED,
    ARB_STAMP,
    ARB_STATE,
    ARB_PROCESS,  # processCollision
    ARB_PLACE,  # its place in the last sub-step's solved list (-1: not in it)
    ARB_FIRST_CONTACT,  # its first row of the contacts section
) = range(ARBITER_COLUMNS)
ARBITER_WORDS = 6
"""Per arbiter e, u, surface_vr (x, y), n (x, y) (bits of doubles)."""

SECTION_WIDTHS = (BODY_WORDS, NODE_COLUMNS, BOX_COLUMNS, PAIR_COLUMNS, ARBITER_COLUMNS,
                  ARBITER_WORDS, CONTACT_WORDS)  # fmt: skip
"""Columns of bodies, nodes, boxes, pairs, arbiters, arbiter words, contacts."""

# What :func:`.restore.restore_state` reports: [code, then how many of each object it lacks].
RESTORE_STATUS = 6
"""Words of a restore's status."""
(
    ST_CODE,  # one of the codes below
    ST_PAIRS,  # pairs missing
    ST_BINS,  # hash-set bins missing
    ST_ARBITERS,  # arbiters missing
    ST_POOL_ROOM,  # room missing in the pooled-arbiter array
    ST_SOLVED_ROOM,  # room missing in the solved-arbiter array
) = range(RESTORE_STATUS)
WRITTEN, NOT_ITS_SHAPES, NEED_OBJECTS, NEED_CONTACT_MEMORY = range(4)
"""Restore codes: written (or, only checking, fits); the target's shapes are not the
state's; more of the engine's objects are needed (their counts follow, nothing written);
more contact memory is needed."""

REFERENCE_WORDS = 6
"""What every space of the world shares (:func:`.selfcheck.reference`): its arbiters'
handlers (pymunk's defaults, globals of the engine: 4 words from ``REF_HANDLERS``) and user
data (``REF_DATA``: none), then the class of its tree index (``REF_TREE_CLASS``)."""
REF_HANDLERS, REF_DATA, REF_TREE_CLASS = 0, 4, 5
