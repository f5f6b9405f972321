"""The engine's part of an exact world snapshot: what one episode's pymunk space carries
from one ``Space.step`` to the next, read into arrays and written back.

Besides the bodies' positions and velocities, Chipmunk (pymunk 7's Munk2D) keeps

* each body's **bias velocity** (``v_bias``, ``w_bias``): the overlap correction of the
  last sub-step, added to the velocity when the next sub-step integrates positions;
* the **cached arbiters**: per pair of touching shapes, the accumulated contact impulses
  (``jnAcc``, ``jtAcc``) that warm-start the next solve, with the stamp and state that
  decide whether they are applied, and when they are forgotten (after
  ``collision_persistence`` sub-steps), and which of them the last sub-step solved
  (``space->arbiters``);
* the space's **time stamp** and the last sub-step's length (``curr_dt``: a warm start is
  scaled by ``dt / curr_dt``);
* the **broad phase**: the dynamic bounding-box tree (its shape, each leaf's enlarged box
  and stamp) and the pairs it caches per leaf with their collision ids, and the same for
  the static tree.  The tree's shape sets the order in which contacts are found, and the
  solver (Gauss-Seidel) visits the contacts in that order, so two spaces with the same
  bodies and different trees drift apart by rounding.  pymunk's ``Space.copy()`` rebuilds
  the tree (and drops the bias velocities): on ``debie2021`` one episode in eight left
  its original within 500 steps, besides a copy costing ~20 ms.

Body sleeping is off in the world's spaces (``sleep_time_threshold`` is infinite), so
the contact graph and idle times carry nothing; the arbiters' links into the bodies'
contact lists are rebuilt by the next step.  Every collision handler is pymunk's default
(the world registers none), so an arbiter's handler pointers are the same globals in
every space.

pymunk exposes neither the trees nor the bias velocities, so :func:`capture` and
:func:`restore` read and write Chipmunk's structs directly, at the offsets of the struct
declarations below.  They follow the debug information of pymunk 7.4.0's
``_chipmunk.abi3.so`` (``gdb -batch -ex 'ptype /o struct cpBBTree' ...``), whose Munk2D
differs from the published sources: a tree keeps its leaves in an array too, each leaf
two lists of pairs (as side a and as side b), each inner node the body its leaves share;
a hash set keeps a list of its active bins.  They are used only on the pymunk versions in
:data:`VERIFIED_PYMUNK`, and only after :func:`snapshot_support` has checked, on a live
space, the fields they touch and a capture / restore round trip that must continue bit
for bit; otherwise snapshots are refused with the reason.  ``restore`` rewires the
target space's own tree nodes, pairs, arbiters and hash-set bins (the same nodes; pairs,
arbiters and bins from the engine's pools, topped up where short with blocks the engine
frees with its tree, cache and space, as its own allocators do), so nothing is freed that
the engine still uses, and the world's Python objects own none of the engine's memory.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import cffi
import numpy as np
import pymunk

from .compiled import jit
from .native import ld8 as _ld8
from .native import ld32 as _ld32
from .native import ld64 as _ld64
from .native import st8 as _st8
from .native import st32 as _st32
from .native import st64 as _st64

if TYPE_CHECKING:
    from .obstacles import Obstacle
    from .physics import EpisodeSpace

VERIFIED_PYMUNK: tuple[str, ...] = ("7.4.0",)
"""pymunk versions on which the struct layouts below were checked and snapshot round trips
were run bit for bit (``tests/shepherd2d/test_snapshot.py``)."""

_CDEF = """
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
_FFI = cffi.FFI()
_FFI.cdef(_CDEF)


def _off(struct: str, field: str) -> int:
    return int(_FFI.offsetof(struct, field))


# Offsets (bytes) read by the kernels; module constants, so numba folds them in.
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
BIN_SIZE = int(_FFI.sizeof("Bin"))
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
PAIR_SIZE = int(_FFI.sizeof("struct Pair"))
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
CONTACT_WORDS = int(_FFI.sizeof("Contact")) // 8
ARBITER_SIZE = int(_FFI.sizeof("struct Arbiter"))
HASH_COEF = np.uint64(3344921057)
"""Chipmunk's ``CP_HASH_COEF_A``: a pair of shapes is cached under a*C ^ b*C."""


@jit()
def _tree_nodes(tree: int) -> np.ndarray:
    """The nodes of a bounding-box tree, depth first (A before B), as addresses (one
    entry -1: the tree holds more nodes than its leaves allow)."""
    n_leaves = np.int64(np.int32(_ld32(_ld64(tree + TR_ARRAY) + AR_NUM)))
    root = _ld64(tree + TR_ROOT)
    if root == 0 or n_leaves <= 0:
        return np.zeros(0, dtype=np.int64)
    out = np.zeros(2 * n_leaves - 1, dtype=np.int64)
    stack = np.zeros(2 * n_leaves + 1, dtype=np.int64)
    top, count = 1, 0
    stack[0] = root
    while top > 0:
        top -= 1
        node = stack[top]
        if count == out.shape[0] or top + 2 > stack.shape[0]:
            return np.full(1, -1, dtype=np.int64)
        out[count] = node
        count += 1
        if _ld64(node + ND_OBJ) == 0:
            stack[top] = _ld64(node + ND_B)
            stack[top + 1] = _ld64(node + ND_A)
            top += 2
    return out[:count]


@jit()
def _index_of(sorted_keys: np.ndarray, order: np.ndarray, key: int) -> int:
    """Position of ``key`` in the array ``sorted_keys`` was sorted from (-1: absent)."""
    i = np.searchsorted(sorted_keys, key)
    if i < sorted_keys.shape[0] and sorted_keys[i] == key:
        return order[i]
    return -1


@jit()
def _hash_bins(hashset: int) -> np.ndarray:
    """The bins of a Chipmunk hash set, table order, as addresses (one entry -1: the
    table does not hold as many bins as the set counts)."""
    size = np.int64(_ld32(hashset + HS_SIZE))
    table = _ld64(hashset + HS_TABLE)
    out = np.zeros(np.int64(_ld32(hashset + HS_ENTRIES)), dtype=np.int64)
    count = 0
    for i in range(size):
        b = _ld64(table + 8 * i)
        while b != 0:
            if count < out.shape[0]:
                out[count] = b
            count += 1
            b = _ld64(b + BIN_NEXT)
    if count != out.shape[0]:
        return np.full(1, -1, dtype=np.int64)
    return out


@jit()
def _list_length(head: int, side: int, limit: int) -> int:
    count = 0
    while head != 0 and count <= limit:
        count += 1
        head = _ld64(head + side + TH_NEXT)
    return count


HEADER = 8
"""Words before the sections of a packed state: [1, bodies, nodes, pairs, arbiters,
contacts, 0, 0]."""
SECTION_WIDTHS = (BD_STATE_WORDS + 3, 8, 4, 3, 9, 6, CONTACT_WORDS)
"""Columns of bodies, nodes, boxes, pairs, arbiters, arbiter words, contacts."""
N_SCALARS = 11


@jit()
def _pack(  # type: ignore[no-untyped-def]
    scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts
):
    """The sections in one array (one array crosses back into Python much faster than ten)."""
    parts = (
        scalars.ravel(),
        bodies.ravel(),
        nodes.ravel(),
        boxes.ravel(),
        pairs.ravel(),
        a_lists.ravel(),
        b_lists.ravel(),
        arbiters.ravel(),
        arb_words.ravel(),
        contacts.ravel(),
    )
    total = HEADER
    for part in parts:
        total += part.shape[0]
    out = np.zeros(total, dtype=np.int64)
    out[0] = 1
    out[1], out[2], out[3] = bodies.shape[0], nodes.shape[0], pairs.shape[0]
    out[4], out[5] = arbiters.shape[0], contacts.shape[0]
    at = HEADER
    for part in parts:
        out[at : at + part.shape[0]] = part
        at += part.shape[0]
    return out


@jit()
def _unpack(data):  # type: ignore[no-untyped-def]
    """Views of a packed state's sections (see :class:`EngineState`)."""
    n_bodies, n_nodes, n_pairs, n_arb, n_contacts = data[1], data[2], data[3], data[4], data[5]
    at = HEADER
    scalars = data[at : at + N_SCALARS]
    at += N_SCALARS
    bodies = data[at : at + n_bodies * (BD_STATE_WORDS + 3)].reshape((n_bodies, BD_STATE_WORDS + 3))
    at += n_bodies * (BD_STATE_WORDS + 3)
    nodes = data[at : at + n_nodes * 8].reshape((n_nodes, 8))
    at += n_nodes * 8
    boxes = data[at : at + n_nodes * 4].reshape((n_nodes, 4))
    at += n_nodes * 4
    pairs = data[at : at + n_pairs * 3].reshape((n_pairs, 3))
    at += n_pairs * 3
    a_lists = data[at : at + n_nodes + 1 + n_pairs]
    at += n_nodes + 1 + n_pairs
    b_lists = data[at : at + n_nodes + 1 + n_pairs]
    at += n_nodes + 1 + n_pairs
    arbiters = data[at : at + n_arb * 9].reshape((n_arb, 9))
    at += n_arb * 9
    arb_words = data[at : at + n_arb * 6].reshape((n_arb, 6))
    at += n_arb * 6
    contacts = data[at : at + n_contacts * CONTACT_WORDS].reshape((n_contacts, CONTACT_WORDS))
    return scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts


@jit()
def _capture(  # type: ignore[no-untyped-def]
    space: int,
    shape_ptrs: np.ndarray,
    body_ptrs: np.ndarray,
    static_body: int,
    reference: np.ndarray,
):
    """Everything of the space the next step reads; see :class:`EngineState`.
    ``reference``: the default handlers and data words, then the tree class."""
    ok = True
    if _ld64(space + SP_SLEEP) != INFINITY_WORD:  # body sleeping must stay off
        ok = False
    if _ld32(_ld64(space + SP_HANDLERS) + HS_ENTRIES) != 0:  # no collision handlers
        ok = False
    shape_order = np.argsort(shape_ptrs)
    shape_sorted = shape_ptrs[shape_order]
    # Bodies: p, v, f, a, w, t, transform, then v_bias, w_bias (raw words).
    bodies = np.zeros((body_ptrs.shape[0], BD_STATE_WORDS + 3), dtype=np.int64)
    for b in range(body_ptrs.shape[0]):
        for w in range(BD_STATE_WORDS):
            bodies[b, w] = _ld64(body_ptrs[b] + BD_STATE + 8 * w)
        for w in range(3):
            bodies[b, BD_STATE_WORDS + w] = _ld64(body_ptrs[b] + BD_BIAS + 8 * w)
    # Trees: dynamic then static, depth first; nodes referenced by index.
    dyn = _ld64(space + SP_DYNAMIC_SHAPES)
    st = _ld64(space + SP_STATIC_SHAPES)
    if _ld64(dyn) != reference[5] or _ld64(st) != reference[5]:  # pymunk's default tree
        return np.zeros(HEADER + N_SCALARS + 2, dtype=np.int64)  # "not read back whole"
    dyn_nodes = _tree_nodes(dyn)
    st_nodes = _tree_nodes(st)
    if (dyn_nodes.shape[0] > 0 and dyn_nodes[0] < 0) or (st_nodes.shape[0] > 0 and st_nodes[0] < 0):
        ok = False
        dyn_nodes = np.zeros(0, dtype=np.int64)
        st_nodes = np.zeros(0, dtype=np.int64)
    n_dyn = dyn_nodes.shape[0]
    nodes_addr = np.concatenate((dyn_nodes, st_nodes))
    n_nodes = nodes_addr.shape[0]
    node_order = np.argsort(nodes_addr)
    node_sorted = nodes_addr[node_order]
    # [shape index (-1: inner, -2: a shape of no table), parent, A, B, stamp, tree, place,
    # shared body (inner nodes: -1 none, B the static body, else that dynamic body)]
    nodes = np.full((n_nodes, 8), -1, dtype=np.int64)
    boxes = np.zeros((n_nodes, 4), dtype=np.int64)
    n_pairs = 0
    for i in range(n_nodes):
        node = nodes_addr[i]
        nodes[i, 5] = 0 if i < n_dyn else 1
        for w in range(4):
            boxes[i, w] = _ld64(node + ND_BB + 8 * w)
        parent = _ld64(node + ND_PARENT)
        if parent != 0:
            nodes[i, 1] = _index_of(node_sorted, node_order, parent)
            if nodes[i, 1] < 0:
                ok = False
        obj = _ld64(node + ND_OBJ)
        if obj != 0:
            shape = _index_of(shape_sorted, shape_order, obj)
            nodes[i, 0] = shape if shape >= 0 else -2
            nodes[i, 4] = np.int64(_ld32(node + ND_A))
            nodes[i, 6] = np.int64(_ld32(node + ND_A + 4))
            n_pairs += _list_length(_ld64(node + ND_B), PR_A, 1 << 30)
        else:
            nodes[i, 2] = _index_of(node_sorted, node_order, _ld64(node + ND_A))
            nodes[i, 3] = _index_of(node_sorted, node_order, _ld64(node + ND_B))
            if nodes[i, 2] < 0 or nodes[i, 3] < 0:
                ok = False
            body = _ld64(node + ND_PAIRS_B)
            if body == static_body:
                nodes[i, 7] = body_ptrs.shape[0]
            elif body != 0:
                nodes[i, 7] = -2
                for b in range(body_ptrs.shape[0]):
                    if body_ptrs[b] == body:
                        nodes[i, 7] = b
                if nodes[i, 7] == -2:
                    ok = False
    # Each tree's leaf array must list its leaves at their recorded places.
    for t, tree in ((0, dyn), (1, st)):
        array = _ld64(tree + TR_ARRAY)
        num = np.int64(np.int32(_ld32(array + AR_NUM)))
        items = _ld64(array + AR_ARR)
        for j in range(num):
            i = _index_of(node_sorted, node_order, _ld64(items + 8 * j))
            if i < 0 or nodes[i, 6] != j or nodes[i, 5] != t or nodes[i, 0] == -1:
                ok = False
    # Pairs: [leaf a, leaf b, id], numbered along the leaves' a-lists; each leaf's
    # a-list and b-list in order (CSR: n + 1 starts, then the items).
    pairs_addr = np.zeros(n_pairs, dtype=np.int64)
    k = 0
    for i in range(n_nodes):
        if nodes[i, 0] == -1:
            continue
        pair = _ld64(nodes_addr[i] + ND_B)
        while pair != 0 and k < n_pairs:
            pairs_addr[k] = pair
            k += 1
            pair = _ld64(pair + PR_A + TH_NEXT)
    pair_order = np.argsort(pairs_addr)
    pair_sorted = pairs_addr[pair_order]
    pairs = np.zeros((n_pairs, 3), dtype=np.int64)
    for p in range(n_pairs):
        pair = pairs_addr[p]
        pairs[p, 0] = _index_of(node_sorted, node_order, _ld64(pair + PR_A + TH_LEAF))
        pairs[p, 1] = _index_of(node_sorted, node_order, _ld64(pair + PR_B + TH_LEAF))
        pairs[p, 2] = np.int64(_ld32(pair + PR_ID))
    a_lists = np.full(n_nodes + 1 + n_pairs, -1, dtype=np.int64)
    b_lists = np.full(n_nodes + 1 + n_pairs, -1, dtype=np.int64)
    at_a, at_b = n_nodes + 1, n_nodes + 1
    for i in range(n_nodes):
        a_lists[i], b_lists[i] = at_a, at_b
        if nodes[i, 0] == -1:
            continue
        node = nodes_addr[i]
        pair, prev = _ld64(node + ND_B), 0
        while pair != 0:
            p = _index_of(pair_sorted, pair_order, pair)
            if at_a >= a_lists.shape[0] or p < 0 or pairs[p, 0] != i:
                ok = False
                break
            if _ld64(pair + PR_A + TH_PREV) != prev:
                ok = False
            a_lists[at_a] = p
            at_a += 1
            prev = pair
            pair = _ld64(pair + PR_A + TH_NEXT)
        pair, prev = _ld64(node + ND_PAIRS_B), 0
        while pair != 0:
            p = _index_of(pair_sorted, pair_order, pair)
            if at_b >= b_lists.shape[0] or p < 0 or pairs[p, 1] != i:
                ok = False
                break
            if _ld64(pair + PR_B + TH_PREV) != prev:
                ok = False
            b_lists[at_b] = p
            at_b += 1
            prev = pair
            pair = _ld64(pair + PR_B + TH_NEXT)
    a_lists[n_nodes], b_lists[n_nodes] = at_a, at_b
    if at_a != a_lists.shape[0] or at_b != b_lists.shape[0]:
        ok = False
    # Arbiters: every cached one, its place in the last step's list (-1: not in it).
    bins = _hash_bins(_ld64(space + SP_CACHED))
    if bins.shape[0] > 0 and bins[0] < 0:
        ok = False
        bins = np.zeros(0, dtype=np.int64)
    n_arb = bins.shape[0]
    solved = _ld64(space + SP_ARBITERS)
    n_solved = np.int64(np.int32(_ld32(solved + AR_NUM)))
    solved_arr = _ld64(solved + AR_ARR)
    # In shape-pair order: the cache's own order is its hash table's (addresses), which
    # no step depends on, and equal states then compare equal.
    n_shapes = shape_ptrs.shape[0]
    keys = np.zeros(n_arb, dtype=np.int64)
    for j in range(n_arb):
        arb = _ld64(bins[j] + BIN_ELT)
        a = _index_of(shape_sorted, shape_order, _ld64(arb + AB_A))
        b = _index_of(shape_sorted, shape_order, _ld64(arb + AB_B))
        if a < 0 or b < 0:
            ok = False
        keys[j] = min(a, b) * n_shapes + max(a, b)
    arb_order = np.argsort(keys)
    # [shape a, shape b, count, swapped, stamp, state, process, list place, first contact]
    arbiters = np.zeros((n_arb, 9), dtype=np.int64)
    arb_words = np.zeros((n_arb, 6), dtype=np.int64)  # e, u, surface_vr, n
    n_contacts = 0
    for j in range(n_arb):
        arb = _ld64(bins[arb_order[j]] + BIN_ELT)
        arbiters[j, 0] = _index_of(shape_sorted, shape_order, _ld64(arb + AB_A))
        arbiters[j, 1] = _index_of(shape_sorted, shape_order, _ld64(arb + AB_B))
        count = np.int64(np.int32(_ld32(arb + AB_COUNT)))
        if count < 0 or count > 64:
            ok = False
            count = 0
        arbiters[j, 2] = count
        arbiters[j, 3] = np.int64(_ld8(arb + AB_SWAPPED))
        arbiters[j, 4] = np.int64(_ld32(arb + AB_STAMP))
        arbiters[j, 5] = np.int64(np.int32(_ld32(arb + AB_STATE)))
        arbiters[j, 6] = np.int64(_ld8(arb + AB_PROCESS))
        arbiters[j, 7] = -1
        for s in range(n_solved):
            if _ld64(solved_arr + 8 * s) == arb:
                arbiters[j, 7] = s
        arbiters[j, 8] = n_contacts
        n_contacts += count
        for w in range(4):
            arb_words[j, w] = _ld64(arb + AB_E + 8 * w)
            if _ld64(arb + AB_HANDLERS + 8 * w) != reference[w]:
                ok = False  # a collision handler of its own: not restorable elsewhere
        for w in range(2):
            arb_words[j, 4 + w] = _ld64(arb + AB_N + 8 * w)
        if _ld64(arb + AB_DATA) != reference[4]:
            ok = False
    placed = np.zeros(n_solved, dtype=np.int64)
    for j in range(n_arb):
        if arbiters[j, 7] >= 0:
            placed[arbiters[j, 7]] += 1
    for s in range(n_solved):
        if placed[s] != 1:
            ok = False  # the last step's list holds an arbiter the cache does not
    contacts = np.zeros((n_contacts, CONTACT_WORDS), dtype=np.int64)
    for j in range(n_arb):
        base = _ld64(_ld64(bins[arb_order[j]] + BIN_ELT) + AB_CONTACTS)
        for c in range(arbiters[j, 2]):
            for w in range(CONTACT_WORDS):
                contacts[arbiters[j, 8] + c, w] = _ld64(base + 8 * (CONTACT_WORDS * c + w))
    for i in range(n_nodes):
        if nodes[i, 0] == -2:
            ok = False  # a leaf of a shape the world does not know
    scalars = np.zeros(11, dtype=np.int64)
    scalars[0] = np.int64(_ld32(space + SP_STAMP))
    scalars[1] = _ld64(space + SP_CURR_DT)
    scalars[2] = np.int64(_ld32(dyn + TR_STAMP))
    scalars[3] = np.int64(_ld32(st + TR_STAMP))
    scalars[4] = _index_of(node_sorted, node_order, _ld64(dyn + TR_ROOT))
    scalars[5] = _index_of(node_sorted, node_order, _ld64(st + TR_ROOT))
    scalars[6] = n_dyn
    scalars[7] = 1 if ok else 0
    scalars[8] = n_solved
    scalars[9] = np.int64(_ld8(dyn + TR_FLAGS)) | (np.int64(_ld8(dyn + TR_FLAGS + 1)) << 8)
    scalars[10] = np.int64(_ld8(st + TR_FLAGS)) | (np.int64(_ld8(st + TR_FLAGS + 1)) << 8)
    return _pack(
        scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts
    )


@jit()
def _tree_leaf_shapes(tree: int, shape_ptrs: np.ndarray) -> np.ndarray:
    """Shape-table indices of a tree's leaves, sorted (-1 for a shape not in the table;
    a single -2: the tree did not read back)."""
    order = np.argsort(shape_ptrs)
    sorted_ptrs = shape_ptrs[order]
    all_nodes = _tree_nodes(tree)
    if all_nodes.shape[0] > 0 and all_nodes[0] < 0:
        return np.full(1, -2, dtype=np.int64)
    out = np.zeros(all_nodes.shape[0], dtype=np.int64)
    count = 0
    for node in all_nodes:
        obj = _ld64(node + ND_OBJ)
        if obj != 0:
            out[count] = _index_of(sorted_ptrs, order, obj)
            count += 1
    return np.sort(out[:count])


@jit()
def _write_thread(pair: int, side: int, prev: int, leaf: int, nxt: int) -> None:
    _st64(pair + side + TH_PREV, prev)
    _st64(pair + side + TH_LEAF, leaf)
    _st64(pair + side + TH_NEXT, nxt)


@jit()
def _thread_lists(
    nodes: np.ndarray, lists: np.ndarray, side: int, pair_addr: np.ndarray, addr: np.ndarray
) -> None:
    for i in range(nodes.shape[0]):
        if nodes[i, 0] < 0:
            continue
        start, end = lists[i], lists[i + 1]
        for at in range(start, end):
            prev = pair_addr[lists[at - 1]] if at > start else 0
            nxt = pair_addr[lists[at + 1]] if at + 1 < end else 0
            _write_thread(pair_addr[lists[at]], side, prev, addr[i], nxt)


@jit()
def _restore(
    space: int,
    shape_ptrs: np.ndarray,
    shape_bodies: np.ndarray,
    body_ptrs: np.ndarray,
    static_body: int,
    data: np.ndarray,
    reference: np.ndarray,
    spare_pairs: np.ndarray,
    spare_arbiters: np.ndarray,
    spare_bins: np.ndarray,
    contact_memory: int,
    contact_capacity: int,
    write: bool,
) -> np.ndarray:
    """Write a captured state into ``space``, or only check that it fits (``write``
    false).  Returns [status, pairs, bins, arbiters, pooled-arbiter room, solved-list
    room]: status 0 written (or fits), 1 the trees' leaves are not the state's, 2 more
    of the engine's objects are needed (the counts after it), nothing written then."""
    scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts = _unpack(
        data
    )
    status = np.zeros(6, dtype=np.int64)
    n_nodes = nodes.shape[0]
    dyn = _ld64(space + SP_DYNAMIC_SHAPES)
    st = _ld64(space + SP_STATIC_SHAPES)
    # The target's nodes: leaves by shape, inner nodes in any order, per tree; its pairs
    # (threaded or pooled) and the spares are the free pairs.
    leaf_of_shape = np.zeros(shape_ptrs.shape[0], dtype=np.int64)
    inner = np.zeros(n_nodes + 2, dtype=np.int64)
    inner_at = np.zeros(3, dtype=np.int64)
    order = np.argsort(shape_ptrs)
    sorted_ptrs = shape_ptrs[order]
    n_pairs = pairs.shape[0]
    n_threaded = 0
    for t in range(2):
        for node in _tree_nodes(dyn if t == 0 else st):
            if node > 0 and _ld64(node + ND_OBJ) != 0:
                n_threaded += _list_length(_ld64(node + ND_B), PR_A, 1 << 30)
    # the free pairs: the target's threaded ones, then from its pool as many as are still
    # needed, then the spares
    free_pairs = np.zeros(max(n_threaded, n_pairs) + spare_pairs.shape[0], dtype=np.int64)
    n_free = 0
    n_inner = 0
    n_leaves = 0
    for t in range(2):
        inner_at[t] = n_inner
        target_nodes = _tree_nodes(dyn if t == 0 else st)
        if target_nodes.shape[0] > 0 and target_nodes[0] < 0:
            status[0] = 1
            return status
        for node in target_nodes:
            obj = _ld64(node + ND_OBJ)
            if obj != 0:
                shape = _index_of(sorted_ptrs, order, obj)
                if shape < 0:
                    status[0] = 1
                    return status
                leaf_of_shape[shape] = node
                n_leaves += 1
                pair = _ld64(node + ND_B)
                while pair != 0 and n_free < n_threaded:
                    free_pairs[n_free] = pair
                    n_free += 1
                    pair = _ld64(pair + PR_A + TH_NEXT)
            else:
                if n_inner == inner.shape[0]:
                    status[0] = 1
                    return status
                inner[n_inner] = node
                n_inner += 1
    inner_at[2] = n_inner
    # The state's leaves must be the target's, tree by tree.
    wanted_inner = np.zeros(2, dtype=np.int64)
    n_wanted = 0
    for i in range(n_nodes):
        if nodes[i, 0] >= 0:
            node = leaf_of_shape[nodes[i, 0]]
            if node == 0:
                status[0] = 1
                return status
            n_wanted += 1
        else:
            wanted_inner[nodes[i, 5]] += 1
    if (
        n_wanted != n_leaves
        or wanted_inner[0] != inner_at[1] - inner_at[0]
        or wanted_inner[1] != inner_at[2] - inner_at[1]
    ):
        status[0] = 1
        return status
    pool_rest = _ld64(dyn + TR_POOLED_PAIRS)  # the pool after the pairs taken from it
    while pool_rest != 0 and n_free < n_pairs:
        free_pairs[n_free] = pool_rest
        n_free += 1
        pool_rest = _ld64(pool_rest + PR_A + TH_NEXT)
    for p in spare_pairs:
        free_pairs[n_free] = p
        n_free += 1
    # Enough of the engine's objects?
    n_arb = arbiters.shape[0]
    cached = _ld64(space + SP_CACHED)
    n_old = np.int64(_ld32(cached + HS_ENTRIES))
    pool = _ld64(space + SP_POOLED_ARBITERS)
    pool_num = np.int64(np.int32(_ld32(pool + AR_NUM)))
    pool_max = np.int64(np.int32(_ld32(pool + AR_MAX)))
    solved = _ld64(space + SP_ARBITERS)
    n_bins = n_old + spare_bins.shape[0]
    b = _ld64(cached + HS_POOLED)
    while b != 0 and n_bins < n_arb:
        n_bins += 1
        b = _ld64(b + BIN_NEXT)
    n_solved_wanted = 0
    for j in range(n_arb):
        if arbiters[j, 7] >= 0:
            n_solved_wanted += 1
    status[1] = max(0, n_pairs - n_free)
    status[2] = max(0, n_arb - n_bins)
    status[3] = max(0, n_arb - n_old - pool_num - spare_arbiters.shape[0])
    status[4] = max(0, pool_num + max(0, n_old - n_arb) - pool_max)
    status[5] = max(0, n_solved_wanted - np.int64(np.int32(_ld32(solved + AR_MAX))))
    if contacts.shape[0] > contact_capacity:
        status[0] = 3
        return status
    if status[1] + status[2] + status[3] + status[4] + status[5] > 0:
        status[0] = 2
        return status
    if not write:
        return status
    # Bodies; their contact-graph lists are rebuilt by the next step.
    for b in range(body_ptrs.shape[0]):
        for w in range(BD_STATE_WORDS):
            _st64(body_ptrs[b] + BD_STATE + 8 * w, bodies[b, w])
        for w in range(3):
            _st64(body_ptrs[b] + BD_BIAS + 8 * w, bodies[b, BD_STATE_WORDS + w])
        _st64(body_ptrs[b] + BD_ARBITERS, 0)
    _st64(static_body + BD_ARBITERS, 0)
    # Snapshot node -> target node.
    addr = np.zeros(n_nodes, dtype=np.int64)
    used = np.zeros(2, dtype=np.int64)
    for i in range(n_nodes):
        if nodes[i, 0] >= 0:
            addr[i] = leaf_of_shape[nodes[i, 0]]
        else:
            t = nodes[i, 5]
            addr[i] = inner[inner_at[t] + used[t]]
            used[t] += 1
    pair_addr = free_pairs[: pairs.shape[0]]
    for i in range(n_nodes):
        node = addr[i]
        for w in range(4):
            _st64(node + ND_BB + 8 * w, boxes[i, w])
        _st64(node + ND_PARENT, addr[nodes[i, 1]] if nodes[i, 1] >= 0 else 0)
        if nodes[i, 0] >= 0:
            _st64(node + ND_OBJ, shape_ptrs[nodes[i, 0]])
            _st32(node + ND_A, np.uint32(nodes[i, 4]))
            _st32(node + ND_A + 4, np.uint32(nodes[i, 6]))
            start, end = a_lists[i], a_lists[i + 1]
            _st64(node + ND_B, pair_addr[a_lists[start]] if end > start else 0)
            start, end = b_lists[i], b_lists[i + 1]
            _st64(node + ND_PAIRS_B, pair_addr[b_lists[start]] if end > start else 0)
        else:
            _st64(node + ND_OBJ, 0)
            _st64(node + ND_A, addr[nodes[i, 2]])
            _st64(node + ND_B, addr[nodes[i, 3]])
            shared = nodes[i, 7]
            if shared < 0:
                _st64(node + ND_PAIRS_B, 0)
            elif shared == body_ptrs.shape[0]:
                _st64(node + ND_PAIRS_B, static_body)
            else:
                _st64(node + ND_PAIRS_B, body_ptrs[shared])
    # Pairs: each thread's neighbours are its leaf's list neighbours.
    _thread_lists(nodes, a_lists, PR_A, pair_addr, addr)
    _thread_lists(nodes, b_lists, PR_B, pair_addr, addr)
    for p in range(pairs.shape[0]):
        _st64(pair_addr[p] + PR_ID, 0)  # the id and its padding
        _st32(pair_addr[p] + PR_ID, np.uint32(pairs[p, 2]))
    pooled = pool_rest  # the pairs left over go back in front of the rest of the pool
    for p in range(n_free - 1, n_pairs - 1, -1):
        _write_thread(free_pairs[p], PR_A, 0, 0, pooled)
        _write_thread(free_pairs[p], PR_B, 0, 0, 0)
        pooled = free_pairs[p]
    _st64(dyn + TR_POOLED_PAIRS, pooled)
    # Each tree's leaf array in the captured order, its root and stamp.
    for t, tree in ((0, dyn), (1, st)):
        items = _ld64(_ld64(tree + TR_ARRAY) + AR_ARR)
        for i in range(n_nodes):
            if nodes[i, 5] == t and nodes[i, 0] >= 0:
                _st64(items + 8 * nodes[i, 6], addr[i])
    _st64(dyn + TR_ROOT, addr[scalars[4]] if scalars[4] >= 0 else 0)
    _st64(st + TR_ROOT, addr[scalars[5]] if scalars[5] >= 0 else 0)
    _st32(dyn + TR_STAMP, np.uint32(scalars[2]))
    _st32(st + TR_STAMP, np.uint32(scalars[3]))
    for tree, flags in ((dyn, scalars[9]), (st, scalars[10])):
        _st8(tree + TR_FLAGS, np.uint8(flags & 0xFF))
        _st8(tree + TR_FLAGS + 1, np.uint8((flags >> 8) & 0xFF))
    # Arbiters: empty the cache (bins to the pool), then insert the captured ones.
    size = np.int64(_ld32(cached + HS_SIZE))
    table = _ld64(cached + HS_TABLE)
    old = np.zeros(np.int64(_ld32(cached + HS_ENTRIES)), dtype=np.int64)
    n_old = 0
    pooled_bins = _ld64(cached + HS_POOLED)
    for i in range(size):
        b = _ld64(table + 8 * i)
        while b != 0:
            nxt = _ld64(b + BIN_NEXT)
            if n_old < old.shape[0]:
                old[n_old] = _ld64(b + BIN_ELT)
                n_old += 1
            _st64(b + BIN_NEXT, pooled_bins)
            _st64(b + BIN_ACTIVE_PREV, 0)
            _st64(b + BIN_ACTIVE_NEXT, 0)
            pooled_bins = b
            b = nxt
        _st64(table + 8 * i, 0)
    active = 0
    for b in spare_bins:
        _st64(b + BIN_NEXT, pooled_bins)
        pooled_bins = b
    pool_arr = _ld64(pool + AR_ARR)
    objects = np.zeros(n_arb, dtype=np.int64)
    spare_at = 0
    for j in range(n_arb):
        if j < n_old:
            objects[j] = old[j]
        elif pool_num > 0:
            pool_num -= 1
            objects[j] = _ld64(pool_arr + 8 * pool_num)
        else:
            objects[j] = spare_arbiters[spare_at]
            spare_at += 1
    for j in range(n_arb, n_old):  # the old arbiters left over go to the pool
        arb = old[j]
        _st64(arb + AB_CONTACTS, 0)
        _st32(arb + AB_COUNT, np.uint32(0))
        for w in range(4):
            _st64(arb + AB_THREADS + 8 * w, 0)
        _st64(pool_arr + 8 * pool_num, arb)
        pool_num += 1
    _st32(pool + AR_NUM, np.uint32(pool_num))
    solved_arr = _ld64(solved + AR_ARR)
    n_solved = 0
    for j in range(n_arb):
        arb = objects[j]
        a, b = shape_ptrs[arbiters[j, 0]], shape_ptrs[arbiters[j, 1]]
        for w in range(4):
            _st64(arb + AB_E + 8 * w, arb_words[j, w])
            _st64(arb + AB_HANDLERS + 8 * w, reference[w])
            _st64(arb + AB_THREADS + 8 * w, 0)
        for w in range(2):
            _st64(arb + AB_N + 8 * w, arb_words[j, 4 + w])
        _st64(arb + AB_DATA, reference[4])
        _st64(arb + AB_A, a)
        _st64(arb + AB_B, b)
        _st64(arb + AB_BODY_A, shape_bodies[arbiters[j, 0]])
        _st64(arb + AB_BODY_B, shape_bodies[arbiters[j, 1]])
        _st32(arb + AB_COUNT, np.uint32(arbiters[j, 2]))
        base = contact_memory + 8 * CONTACT_WORDS * arbiters[j, 8]
        _st64(arb + AB_CONTACTS, base if arbiters[j, 2] > 0 else 0)
        for c in range(arbiters[j, 2]):
            for w in range(CONTACT_WORDS):
                _st64(base + 8 * (CONTACT_WORDS * c + w), contacts[arbiters[j, 8] + c, w])
        _st8(arb + AB_SWAPPED, np.uint8(arbiters[j, 3]))
        _st32(arb + AB_STAMP, np.uint32(arbiters[j, 4]))
        _st32(arb + AB_STATE, np.uint32(arbiters[j, 5]))
        _st8(arb + AB_PROCESS, np.uint8(arbiters[j, 6]))
        key = (np.uint64(a) * HASH_COEF) ^ (np.uint64(b) * HASH_COEF)
        bin_ = pooled_bins
        pooled_bins = _ld64(bin_ + BIN_NEXT)
        slot = table + 8 * np.int64(key % np.uint64(size))
        _st64(bin_ + BIN_ELT, arb)
        _st64(bin_ + BIN_HASH, np.int64(key))
        _st64(bin_ + BIN_NEXT, _ld64(slot))
        _st64(slot, bin_)
        _st64(bin_ + BIN_ACTIVE_PREV, 0)  # the active list, newest first, as chipmunk keeps it
        _st64(bin_ + BIN_ACTIVE_NEXT, active)
        if active != 0:
            _st64(active + BIN_ACTIVE_PREV, bin_)
        active = bin_
        if arbiters[j, 7] >= 0:
            _st64(solved_arr + 8 * arbiters[j, 7], arb)
            n_solved += 1
    _st64(cached + HS_POOLED, pooled_bins)
    _st64(cached + HS_ACTIVE, active)
    _st32(cached + HS_ENTRIES, np.uint32(n_arb))
    _st32(solved + AR_NUM, np.uint32(n_solved))
    _st32(space + SP_STAMP, np.uint32(scalars[0]))
    _st64(space + SP_CURR_DT, scalars[1])
    return status


# ---------------------------------------------------------------------- Python side


@dataclass(frozen=True, eq=False)
class EngineState:
    """One space's state between two steps, as raw 64-bit words (bit-exact copies of the
    engine's doubles, stamps and ids) referring to shapes by their place in the
    episode's shape table (its bodies' circles, the walls, then each obstacle's shapes
    in the world's order), packed in one NumPy array: it pickles and compares exactly.
    The properties are views of its sections."""

    data: np.ndarray
    """[1, B, n, P, A, C, 0, 0], then the sections below, one after the other."""

    def arrays(self) -> tuple[np.ndarray, ...]:
        """The sections: scalars, bodies, nodes, boxes, pairs, a_lists, b_lists,
        arbiters, arb_words, contacts."""
        d = self.data
        n_bodies, n_nodes, n_pairs, n_arb, n_contacts = (int(v) for v in d[1:6])
        out = [d[HEADER : HEADER + N_SCALARS]]
        at = HEADER + N_SCALARS
        for rows, width in (
            (n_bodies, SECTION_WIDTHS[0]),
            (n_nodes, SECTION_WIDTHS[1]),
            (n_nodes, SECTION_WIDTHS[2]),
            (n_pairs, SECTION_WIDTHS[3]),
            (n_nodes + 1 + n_pairs, 0),
            (n_nodes + 1 + n_pairs, 0),
            (n_arb, SECTION_WIDTHS[4]),
            (n_arb, SECTION_WIDTHS[5]),
            (n_contacts, SECTION_WIDTHS[6]),
        ):
            size = rows * max(width, 1)
            part = d[at : at + size]
            out.append(part.reshape(rows, width) if width else part)
            at += size
        return tuple(out)

    @property
    def scalars(self) -> np.ndarray:
        """[space stamp, curr_dt, dynamic tree stamp, static tree stamp, dynamic root,
        static root, dynamic nodes, read back whole, arbiters solved last, dynamic tree
        flags, static tree flags]"""
        return self.arrays()[0]

    @property
    def bodies(self) -> np.ndarray:
        """(B, 18) per body: p, v, f, a, w, t, transform, v_bias, w_bias."""
        return self.arrays()[1]

    @property
    def nodes(self) -> np.ndarray:
        """(n, 8) per tree node (the dynamic tree's, then the static tree's, depth first):
        shape index (-1: inner node), parent, child A, child B, stamp, tree, place in the
        tree's leaf array, the body an inner node's leaves share (-1: none; B: the
        static body)."""
        return self.arrays()[2]

    @property
    def pairs(self) -> np.ndarray:
        """(P, 3) each pair the broad phase caches: leaf a, leaf b, collision id (each
        leaf's lists of the pairs it is side a and side b of follow, in order)."""
        return self.arrays()[4]

    @property
    def arbiters(self) -> np.ndarray:
        """(A, 9) each cached arbiter: shapes a and b, contacts, swapped, stamp, state,
        processCollision, place in the last step's list (-1: none), first contact row
        (their e, u, surface_vr, n and contacts follow)."""
        return self.arrays()[7]

    @property
    def contacts(self) -> np.ndarray:
        """(C, 12) the contacts: r1, r2, nMass, tMass, bounce, jnAcc, jtAcc, jBias, bias,
        hash."""
        return self.arrays()[9]

    def same_as(self, other: EngineState) -> bool:
        """Bit for bit the same state."""
        return self.data.shape == other.data.shape and bool(np.array_equal(self.data, other.data))


def _address(cdata: object) -> int:
    from pymunk._chipmunk import ffi

    return int(ffi.cast("uintptr_t", cdata))


@dataclass
class _Table:
    """An episode space's shapes and bodies as addresses, in shape-table order."""

    key: tuple[int, ...]
    space: int
    shapes: np.ndarray
    shape_bodies: np.ndarray
    bodies: np.ndarray
    static_body: int
    n_dynamic: int


def _table(episode: EpisodeSpace, obstacles: Sequence[Obstacle]) -> _Table:
    key = (id(episode.space), episode.revision, *(id(o) for o in obstacles))
    cached = getattr(episode, "_engine_table", None)
    if cached is not None and cached.key == key:
        return cached
    shapes = list(episode.circles) + list(episode.walls)
    for obstacle in obstacles:
        shapes += episode.obstacle_shapes[id(obstacle)]
    static = _address(episode.space.static_body._body)
    table = _Table(
        key=key,
        space=_address(episode.space._space),
        shapes=np.array([_address(s._shape) for s in shapes], dtype=np.int64),
        shape_bodies=np.array(
            [
                _address(s.body._body) if s.body is not episode.space.static_body else static
                for s in shapes
            ],
            dtype=np.int64,
        ),
        bodies=np.array([_address(b._body) for b in episode.bodies], dtype=np.int64),
        static_body=static,
        n_dynamic=len(episode.circles),
    )
    episode._engine_table = table  # type: ignore[attr-defined]
    return table


class SnapshotUnsupportedError(RuntimeError):
    """Exact snapshots are not available with the installed pymunk (the reason says why)."""


def capture(episode: EpisodeSpace, obstacles: Sequence[Obstacle]) -> EngineState:
    """The state of ``episode``'s space between two steps (``obstacles``: the world's, in
    order, naming the static shapes); SnapshotUnsupportedError where it cannot be exact."""
    ok, reason = snapshot_support()
    if not ok:
        raise SnapshotUnsupportedError(f"snapshot: {reason}")
    return _read(episode, obstacles)


def _read(episode: EpisodeSpace, obstacles: Sequence[Obstacle]) -> EngineState:
    if episode.space.threaded:
        raise SnapshotUnsupportedError("snapshot: threaded spaces are not supported")
    table = _table(episode, obstacles)
    data = _capture(table.space, table.shapes, table.bodies, table.static_body, _reference())
    if data[HEADER + 7] != 1:
        raise SnapshotUnsupportedError(
            "snapshot: the space does not read back whole (it must keep pymunk's default "
            "tree index and collision handlers, and body sleeping off)"
        )
    return EngineState(data)


_NO_ADDRESSES = np.zeros(0, dtype=np.int64)


def _call_restore(
    episode: EpisodeSpace,
    table: _Table,
    state: EngineState,
    keep: _Keep | None,
    write: bool,
) -> np.ndarray:
    return _restore(  # type: ignore[no-any-return]
        table.space,
        table.shapes,
        table.shape_bodies,
        table.bodies,
        table.static_body,
        state.data,
        _reference(),
        keep.spare_pairs if keep is not None else _NO_ADDRESSES,
        keep.spare_arbiters if keep is not None else _NO_ADDRESSES,
        keep.spare_bins if keep is not None else _NO_ADDRESSES,
        keep.contacts if keep is not None else 0,
        keep.contact_capacity if keep is not None else 0,
        write,
    )


def mismatch(episode: EpisodeSpace, obstacles: Sequence[Obstacle], state: EngineState) -> str:
    """Why ``state`` cannot be written into ``episode`` ('' if it can)."""
    table = _table(episode, obstacles)
    if int(state.data[1]) != table.bodies.shape[0]:
        return f"{int(state.data[1])} bodies in the snapshot, {table.bodies.shape[0]} here"
    status = _call_restore(episode, table, state, None, False)
    if status[0] == 1:
        return "its space's shapes are not the snapshot's (walls, obstacles, bodies)"
    return ""


def _raw_tree(space: int, which: int) -> int:
    offset = SP_DYNAMIC_SHAPES if which == 0 else SP_STATIC_SHAPES
    return int(ctypes.c_int64.from_address(space + offset).value)


class _Keep:
    """Where a space's restored contacts live (a block of the engine's memory, see
    :func:`_engine_block`), and the spares a restore found missing: addresses of pairs,
    bins and arbiters handed over from blocks of the engine's memory."""

    def __init__(self) -> None:
        self.contacts = 0
        self.contact_capacity = 0
        self.spare_pairs = _NO_ADDRESSES
        self.spare_bins = _NO_ADDRESSES
        self.spare_arbiters = _NO_ADDRESSES


_libc = ctypes.CDLL(None)
_libc.realloc.restype = ctypes.c_void_p
_libc.realloc.argtypes = (ctypes.c_void_p, ctypes.c_size_t)
_libc.calloc.restype = ctypes.c_void_p
_libc.calloc.argtypes = (ctypes.c_size_t, ctypes.c_size_t)


def _grow_array(array: int, more: int) -> None:
    """Give a Chipmunk ``cpArray`` room for ``more`` entries (what ``cpArrayPush`` does,
    with the same allocator)."""
    cap = ctypes.c_int.from_address(array + AR_MAX)
    arr = ctypes.c_void_p.from_address(array + AR_ARR)
    new_cap = max(cap.value + more, 3 * (cap.value + 1) // 2)
    grown = _libc.realloc(arr.value, new_cap * 8)
    if not grown:
        raise MemoryError("restore: could not grow an engine array")
    arr.value = grown
    cap.value = new_cap


def _engine_block(owner_buffers: int, count: int, size: int) -> np.ndarray:
    """``count`` zeroed slots of ``size`` bytes in one block of memory that the engine
    frees with the object owning ``owner_buffers`` (the ``cpArray`` of buffers a tree, a
    hash set or the space allocates its pairs, bins or arbiters in; the same allocator).
    Returns the slots' addresses."""
    block = _libc.calloc(max(1, count), size)
    if not block:
        raise MemoryError("restore: could not allocate engine memory")
    num = ctypes.c_int.from_address(owner_buffers + AR_NUM)
    if num.value >= ctypes.c_int.from_address(owner_buffers + AR_MAX).value:
        _grow_array(owner_buffers, 1)
    arr = ctypes.c_void_p.from_address(owner_buffers + AR_ARR).value
    ctypes.c_void_p.from_address(arr + 8 * num.value).value = block
    num.value += 1
    return block + size * np.arange(count, dtype=np.int64)


def _word(address: int) -> int:
    return int(ctypes.c_int64.from_address(address).value)


def restore(episode: EpisodeSpace, obstacles: Sequence[Obstacle], state: EngineState) -> None:
    """Write ``state`` into ``episode``'s space (``mismatch`` must have returned '')."""
    table = _table(episode, obstacles)
    keep = episode.__dict__.get("_engine_keep")
    if keep is None:
        keep = episode._engine_keep = _Keep()  # type: ignore[attr-defined]
    for _ in range(4):
        status = _call_restore(episode, table, state, keep, True)
        if status[0] == 0:
            keep.spare_pairs = keep.spare_bins = keep.spare_arbiters = _NO_ADDRESSES
            return
        if status[0] == 1:
            raise ValueError("restore: the space's shapes are not the snapshot's")
        if status[0] == 3:
            capacity = max(64, 2 * int(state.data[5]))
            keep.contacts = int(
                _engine_block(_word(table.space + SP_BUFFERS), 1, capacity * 8 * CONTACT_WORDS)[0]
            )
            keep.contact_capacity = capacity
            continue
        _top_up(table, keep, status)
    raise RuntimeError("restore: the engine's pools could not be topped up")


def _top_up(table: _Table, keep: _Keep, needs: np.ndarray) -> None:
    """What a restore found missing: pairs, bins, arbiters (from blocks of the engine's
    memory that it frees with the tree, the arbiter cache and the space), room in the
    pooled-arbiter and solved-arbiter arrays."""
    space = table.space
    if needs[1]:
        buffers = _word(_word(space + SP_DYNAMIC_SHAPES) + TR_BUFFERS)
        keep.spare_pairs = _engine_block(buffers, int(needs[1]), PAIR_SIZE)
    if needs[2]:
        buffers = _word(_word(space + SP_CACHED) + HS_BUFFERS)
        keep.spare_bins = _engine_block(buffers, int(needs[2]), BIN_SIZE)
    if needs[3]:
        keep.spare_arbiters = _engine_block(_word(space + SP_BUFFERS), int(needs[3]), ARBITER_SIZE)
    if needs[4]:
        _grow_array(_word(space + SP_POOLED_ARBITERS), int(needs[4]))
    if needs[5]:
        _grow_array(_word(space + SP_ARBITERS), int(needs[5]))


# ---------------------------------------------------------------------- the check


def _probe_space(seed: int) -> tuple[EpisodeSpace, list[Obstacle]]:
    """A small world-like space: walls, two obstacles, bodies packed to touch."""
    from .obstacles import CircleObstacle, PolygonObstacle
    from .physics import EpisodeSpace

    rng = np.random.default_rng(seed)
    bodies = []
    for i in range(12):
        x = 8.0 + 1.1 * (i % 4) + 0.01 * rng.random()
        y = 8.0 + 1.1 * (i // 4) + 0.01 * rng.random()
        bodies.append((np.array([x, y]), 0.6, 1.0 if i < 10 else 4.0))
    episode = EpisodeSpace(size=30.0, solver_iterations=10, bodies=bodies)
    obstacles: list[Obstacle] = [
        PolygonObstacle(points=((14.0, 6.0), (20.0, 6.0), (20.0, 12.0), (14.0, 12.0))),
        CircleObstacle(center=(9.5, 15.5), radius=2.5),
    ]
    for o in obstacles:
        episode.add_obstacle(o)
    return episode, obstacles


def _drive(episode: EpisodeSpace, steps: int, seed: int) -> np.ndarray:
    """Push the probe's bodies at each other and into the obstacles for ``steps`` steps
    (two sub-steps each, as the world does); their positions after each."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(steps):
        for body in episode.bodies:
            target = np.array([15.0, 11.0]) - np.array(body.position)
            v = 2.0 * target / max(1.0, float(np.linalg.norm(target))) + rng.normal(0, 0.5, 2)
            body.velocity = (float(v[0]), float(v[1]))
        for _ in range(2):
            episode.space.step(0.5)
        out.append([tuple(b.position) for b in episode.bodies])
    return np.array(out)


@lru_cache(maxsize=1)
def _reference() -> np.ndarray:
    """What every space of the world shares: its arbiters' handlers (pymunk's defaults,
    globals of the engine) and user data (none), then the class of its tree index."""
    episode, _ = _probe_space(0)
    _drive(episode, 3, 0)
    space = _address(episode.space._space)
    tree = _raw_tree(space, 0)
    klass = int(ctypes.c_int64.from_address(tree).value)
    arbiters = episode.space._get_arbiters()
    if not arbiters:
        raise SnapshotUnsupportedError("the probe space made no contacts")
    a = _FFI.cast("struct Arbiter *", _address(arbiters[0]))
    handlers = [
        int(_FFI.cast("uintptr_t", h)) for h in (a.handlerAB, a.handlerBA, a.handlerA, a.handlerB)
    ]
    return np.array([*handlers, 0, klass], dtype=np.int64)


def _check_layout() -> str:
    """'' if every field the kernels touch reads back what pymunk says it is."""
    from pymunk._chipmunk import ffi, lib

    fields = {n: f.offset for n, f in ffi.typeof("struct cpArbiter").fields}
    ours = {n: f.offset for n, f in _FFI.typeof("struct Arbiter").fields}
    if fields != ours or ffi.sizeof("struct cpContact") != _FFI.sizeof("Contact"):
        return "pymunk's arbiter or contact struct differs from the expected one"
    episode, obstacles = _probe_space(1)
    episode.space.iterations = 13
    episode.space.collision_slop = 0.0625
    _drive(episode, 4, 1)
    space = _FFI.cast("Space *", _address(episode.space._space))
    s = episode.space
    if (
        space.iterations != 13
        or space.collisionSlop != 0.0625
        or space.collisionPersistence != s.collision_persistence
        or space.stamp != lib.cpSpaceGetTimestamp(s._space)
        or space.curr_dt != lib.cpSpaceGetCurrentTimeStep(s._space)
        or space.shapeIDCounter != lib.cpSpaceGetShapeIDCounter(s._space)
        or space.locked != 0
        or space.dynamicBodies.num != len(episode.bodies)
        or [
            int(_FFI.cast("uintptr_t", space.dynamicBodies.arr[i]))
            for i in range(space.dynamicBodies.num)
        ]
        != [_address(b._body) for b in episode.bodies]
        or space.dynamicShapes.staticIndex != space.staticShapes
        or space.staticShapes.dynamicIndex != space.dynamicShapes
        or space.sleepTimeThreshold != s.sleep_time_threshold
        or space.collisionHandlers.entries != 0
    ):
        return "the space struct differs from the expected one"
    arbiters = {_address(a) for a in s._get_arbiters()}
    if not arbiters or space.cachedArbiters.entries != len(arbiters):
        return "the arbiter cache differs from the expected one"
    if (
        not {int(_FFI.cast("uintptr_t", space.arbiters.arr[i])) for i in range(space.arbiters.num)}
        <= arbiters
    ):
        return "the solved-arbiter list differs from the expected one"
    for body in episode.bodies:
        b = _FFI.cast("Body *", _address(body._body))
        if (
            b.m != body.mass
            or b.p.x != body.position.x
            or b.v.y != body.velocity.y
            or b.i_inv != 0.0
            or int(_FFI.cast("uintptr_t", b.space)) != _address(s._space)
        ):
            return "the body struct differs from the expected one"

    # v_bias: with p and v zeroed, one unit of integration moves a body by exactly v_bias.
    def bias_of(body: pymunk.Body) -> float:
        b = _FFI.cast("Body *", _address(body._body))
        return abs(b.v_bias.x) + abs(b.v_bias.y)

    body = max(episode.bodies, key=bias_of)
    if bias_of(body) == 0.0:
        return "the probe space left no bias velocity to check"
    b = _FFI.cast("Body *", _address(body._body))
    bias = (b.v_bias.x, b.v_bias.y)
    body.position, body.velocity = (0.0, 0.0), (0.0, 0.0)
    lib.cpBodyUpdatePosition(body._body, 1.0)
    if tuple(body.position) != bias or (b.v_bias.x, b.v_bias.y) != (0.0, 0.0):
        return "the bias velocity is not where it was expected"
    table = _table(episode, obstacles)
    for t, count in ((0, len(episode.bodies)), (1, len(table.shapes) - len(episode.bodies))):
        tree = _FFI.cast("BBTree *", _raw_tree(_address(s._space), t))
        if tree.leaves.entries != count or tree.leafArray.num != count:
            return "the tree struct differs from the expected one"
        leaves = _tree_leaf_shapes(_raw_tree(_address(s._space), t), table.shapes)
        expected = np.arange(count) + (0 if t == 0 else len(episode.bodies))
        if not np.array_equal(leaves, expected):
            return "the tree's leaves are not the space's shapes"
    return ""


def _check_round_trip() -> str:
    """'' if a captured state written into another space continues bit for bit."""
    source, obstacles = _probe_space(2)
    target, target_obstacles = _probe_space(2)
    _drive(source, 6, 3)
    _drive(target, 9, 4)  # another history: other trees, arbiters and stamps
    state = _read(source, obstacles)
    why = mismatch(target, target_obstacles, state)
    if why:
        return why
    restore(target, target_obstacles, state)
    if not _read(target, target_obstacles).same_as(state):
        return "a restored space does not read back as the captured state"
    a, b = _drive(source, 40, 5), _drive(target, 40, 5)
    if not np.array_equal(a, b):
        return "a restored space does not continue as its original"
    return ""


@lru_cache(maxsize=1)
def snapshot_support() -> tuple[bool, str]:
    """Whether exact snapshots work with the installed pymunk, and why (not): its version
    must be verified and the struct layouts and a round trip must check out."""
    if pymunk.version not in VERIFIED_PYMUNK:
        verified = ", ".join(VERIFIED_PYMUNK)
        return False, f"pymunk {pymunk.version} is not verified for snapshots; verified: {verified}"
    try:
        why = _check_layout() or _check_round_trip()
    except SnapshotUnsupportedError as exc:
        why = str(exc)
    if why:
        return False, f"pymunk {pymunk.version}: {why}"
    return True, f"pymunk {pymunk.version} verified"
