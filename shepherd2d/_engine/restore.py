"""Writing a packed state back into an episode space (:func:`restore_state`).

The target space's own tree nodes, pairs, arbiters and hash-set bins are rewired to the
state's (the same nodes; pairs, arbiters and bins from the engine's pools, topped up where
short with blocks the engine frees with its tree, cache and space, see :mod:`.memory`), so
nothing is freed that the engine still uses, and no Python object owns engine memory.
"""

from __future__ import annotations

import numpy as np

from ..compiled import jit
from .capture import index_of, list_length, tree_nodes, unpack
from .layout import (
    AB_A,
    AB_B,
    AB_BODY_A,
    AB_BODY_B,
    AB_CONTACTS,
    AB_COUNT,
    AB_DATA,
    AB_E,
    AB_HANDLERS,
    AB_N,
    AB_PROCESS,
    AB_STAMP,
    AB_STATE,
    AB_SWAPPED,
    AB_THREADS,
    AR_ARR,
    AR_MAX,
    AR_NUM,
    ARB_COUNT,
    ARB_FIRST_CONTACT,
    ARB_PLACE,
    ARB_PROCESS,
    ARB_SHAPE_A,
    ARB_SHAPE_B,
    ARB_STAMP,
    ARB_STATE,
    ARB_SWAPPED,
    ARBITER_COLUMNS,
    ARBITER_WORDS,
    BD_ARBITERS,
    BD_BIAS,
    BD_STATE,
    BD_STATE_WORDS,
    BIN_ACTIVE_NEXT,
    BIN_ACTIVE_PREV,
    BIN_ELT,
    BIN_HASH,
    BIN_NEXT,
    BODY_BIAS,
    BODY_WORDS,
    BOX_COLUMNS,
    CONTACT_WORDS,
    FORMAT,
    H_ARBITERS,
    H_BODIES,
    H_CONTACTS,
    H_FORMAT,
    H_NODES,
    H_PAIRS,
    HASH_COEF,
    HEADER,
    HS_ACTIVE,
    HS_ENTRIES,
    HS_POOLED,
    HS_SIZE,
    HS_TABLE,
    N_SCALARS,
    ND_A,
    ND_B,
    ND_BB,
    ND_OBJ,
    ND_PAIRS_B,
    ND_PARENT,
    NEED_CONTACT_MEMORY,
    NEED_OBJECTS,
    NODE_A,
    NODE_B,
    NODE_COLUMNS,
    NODE_PARENT,
    NODE_PLACE,
    NODE_SHAPE,
    NODE_SHARED,
    NODE_STAMP,
    NODE_TREE,
    NOT_ITS_SHAPES,
    PAIR_COLUMNS,
    PAIR_ID,
    PAIR_LEAF_A,
    PAIR_LEAF_B,
    PR_A,
    PR_B,
    PR_ID,
    REF_DATA,
    REF_HANDLERS,
    RESTORE_STATUS,
    SC_CURR_DT,
    SC_DYN_FLAGS,
    SC_DYN_NODES,
    SC_DYN_ROOT,
    SC_DYN_STAMP,
    SC_SOLVED,
    SC_SPACE_STAMP,
    SC_STATIC_FLAGS,
    SC_STATIC_ROOT,
    SC_STATIC_STAMP,
    SC_WHOLE,
    SP_ARBITERS,
    SP_CACHED,
    SP_CURR_DT,
    SP_DYNAMIC_SHAPES,
    SP_POOLED_ARBITERS,
    SP_STAMP,
    SP_STATIC_SHAPES,
    ST_ARBITERS,
    ST_BINS,
    ST_CODE,
    ST_PAIRS,
    ST_POOL_ROOM,
    ST_SOLVED_ROOM,
    TH_LEAF,
    TH_NEXT,
    TH_PREV,
    TR_ARRAY,
    TR_FLAGS,
    TR_POOLED_PAIRS,
    TR_ROOT,
    TR_STAMP,
)
from .native import ld32 as _ld32
from .native import ld64 as _ld64
from .native import st8 as _st8
from .native import st32 as _st32
from .native import st64 as _st64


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
        if nodes[i, NODE_SHAPE] < 0:
            continue
        start, end = lists[i], lists[i + 1]
        for at in range(start, end):
            prev = pair_addr[lists[at - 1]] if at > start else 0
            nxt = pair_addr[lists[at + 1]] if at + 1 < end else 0
            _write_thread(pair_addr[lists[at]], side, prev, addr[i], nxt)


@jit()
def restore_state(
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
    scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts = unpack(
        data
    )
    status = np.zeros(RESTORE_STATUS, dtype=np.int64)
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
        for node in tree_nodes(dyn if t == 0 else st):
            if node > 0 and _ld64(node + ND_OBJ) != 0:
                n_threaded += list_length(_ld64(node + ND_B), PR_A, 1 << 30)
    # the free pairs: the target's threaded ones, then from its pool as many as are still
    # needed, then the spares
    free_pairs = np.zeros(max(n_threaded, n_pairs) + spare_pairs.shape[0], dtype=np.int64)
    n_free = 0
    n_inner = 0
    n_leaves = 0
    for t in range(2):
        inner_at[t] = n_inner
        target_nodes = tree_nodes(dyn if t == 0 else st)
        if target_nodes.shape[0] > 0 and target_nodes[0] < 0:
            status[ST_CODE] = NOT_ITS_SHAPES
            return status
        for node in target_nodes:
            obj = _ld64(node + ND_OBJ)
            if obj != 0:
                shape = index_of(sorted_ptrs, order, obj)
                if shape < 0:
                    status[ST_CODE] = NOT_ITS_SHAPES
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
                    status[ST_CODE] = NOT_ITS_SHAPES
                    return status
                inner[n_inner] = node
                n_inner += 1
    inner_at[2] = n_inner
    # The state's leaves must be the target's, tree by tree.
    wanted_inner = np.zeros(2, dtype=np.int64)
    n_wanted = 0
    for i in range(n_nodes):
        if nodes[i, NODE_SHAPE] >= 0:
            node = leaf_of_shape[nodes[i, NODE_SHAPE]]
            if node == 0:
                status[ST_CODE] = NOT_ITS_SHAPES
                return status
            n_wanted += 1
        else:
            wanted_inner[nodes[i, NODE_TREE]] += 1
    if (
        n_wanted != n_leaves
        or wanted_inner[0] != inner_at[1] - inner_at[0]
        or wanted_inner[1] != inner_at[2] - inner_at[1]
    ):
        status[ST_CODE] = NOT_ITS_SHAPES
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
        if arbiters[j, ARB_PLACE] >= 0:
            n_solved_wanted += 1
    status[ST_PAIRS] = max(0, n_pairs - n_free)
    status[ST_BINS] = max(0, n_arb - n_bins)
    status[ST_ARBITERS] = max(0, n_arb - n_old - pool_num - spare_arbiters.shape[0])
    status[ST_POOL_ROOM] = max(0, pool_num + max(0, n_old - n_arb) - pool_max)
    status[ST_SOLVED_ROOM] = max(0, n_solved_wanted - np.int64(np.int32(_ld32(solved + AR_MAX))))
    if contacts.shape[0] > contact_capacity:
        status[ST_CODE] = NEED_CONTACT_MEMORY
        return status
    if (
        status[ST_PAIRS]
        + status[ST_BINS]
        + status[ST_ARBITERS]
        + status[ST_POOL_ROOM]
        + status[ST_SOLVED_ROOM]
        > 0
    ):
        status[ST_CODE] = NEED_OBJECTS
        return status
    if not write:
        return status
    # Bodies; their contact-graph lists are rebuilt by the next step.
    for b in range(body_ptrs.shape[0]):
        for w in range(BD_STATE_WORDS):
            _st64(body_ptrs[b] + BD_STATE + 8 * w, bodies[b, w])
        for w in range(3):
            _st64(body_ptrs[b] + BD_BIAS + 8 * w, bodies[b, BODY_BIAS + w])
        _st64(body_ptrs[b] + BD_ARBITERS, 0)
    _st64(static_body + BD_ARBITERS, 0)
    # Snapshot node -> target node.
    addr = np.zeros(n_nodes, dtype=np.int64)
    used = np.zeros(2, dtype=np.int64)
    for i in range(n_nodes):
        if nodes[i, NODE_SHAPE] >= 0:
            addr[i] = leaf_of_shape[nodes[i, NODE_SHAPE]]
        else:
            t = nodes[i, NODE_TREE]
            addr[i] = inner[inner_at[t] + used[t]]
            used[t] += 1
    pair_addr = free_pairs[: pairs.shape[0]]
    for i in range(n_nodes):
        node = addr[i]
        for w in range(4):
            _st64(node + ND_BB + 8 * w, boxes[i, w])
        _st64(node + ND_PARENT, addr[nodes[i, NODE_PARENT]] if nodes[i, NODE_PARENT] >= 0 else 0)
        if nodes[i, NODE_SHAPE] >= 0:
            _st64(node + ND_OBJ, shape_ptrs[nodes[i, NODE_SHAPE]])
            _st32(node + ND_A, np.uint32(nodes[i, NODE_STAMP]))
            _st32(node + ND_A + 4, np.uint32(nodes[i, NODE_PLACE]))
            start, end = a_lists[i], a_lists[i + 1]
            _st64(node + ND_B, pair_addr[a_lists[start]] if end > start else 0)
            start, end = b_lists[i], b_lists[i + 1]
            _st64(node + ND_PAIRS_B, pair_addr[b_lists[start]] if end > start else 0)
        else:
            _st64(node + ND_OBJ, 0)
            _st64(node + ND_A, addr[nodes[i, NODE_A]])
            _st64(node + ND_B, addr[nodes[i, NODE_B]])
            shared = nodes[i, NODE_SHARED]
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
        _st32(pair_addr[p] + PR_ID, np.uint32(pairs[p, PAIR_ID]))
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
            if nodes[i, NODE_TREE] == t and nodes[i, NODE_SHAPE] >= 0:
                _st64(items + 8 * nodes[i, NODE_PLACE], addr[i])
    _st64(dyn + TR_ROOT, addr[scalars[SC_DYN_ROOT]] if scalars[SC_DYN_ROOT] >= 0 else 0)
    _st64(st + TR_ROOT, addr[scalars[SC_STATIC_ROOT]] if scalars[SC_STATIC_ROOT] >= 0 else 0)
    _st32(dyn + TR_STAMP, np.uint32(scalars[SC_DYN_STAMP]))
    _st32(st + TR_STAMP, np.uint32(scalars[SC_STATIC_STAMP]))
    for tree, flags in ((dyn, scalars[SC_DYN_FLAGS]), (st, scalars[SC_STATIC_FLAGS])):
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
        a, b = shape_ptrs[arbiters[j, ARB_SHAPE_A]], shape_ptrs[arbiters[j, ARB_SHAPE_B]]
        for w in range(4):
            _st64(arb + AB_E + 8 * w, arb_words[j, w])
            _st64(arb + AB_HANDLERS + 8 * w, reference[REF_HANDLERS + w])
            _st64(arb + AB_THREADS + 8 * w, 0)
        for w in range(2):
            _st64(arb + AB_N + 8 * w, arb_words[j, 4 + w])
        _st64(arb + AB_DATA, reference[REF_DATA])
        _st64(arb + AB_A, a)
        _st64(arb + AB_B, b)
        _st64(arb + AB_BODY_A, shape_bodies[arbiters[j, ARB_SHAPE_A]])
        _st64(arb + AB_BODY_B, shape_bodies[arbiters[j, ARB_SHAPE_B]])
        _st32(arb + AB_COUNT, np.uint32(arbiters[j, ARB_COUNT]))
        base = contact_memory + 8 * CONTACT_WORDS * arbiters[j, ARB_FIRST_CONTACT]
        _st64(arb + AB_CONTACTS, base if arbiters[j, ARB_COUNT] > 0 else 0)
        for c in range(arbiters[j, ARB_COUNT]):
            for w in range(CONTACT_WORDS):
                _st64(
                    base + 8 * (CONTACT_WORDS * c + w),
                    contacts[arbiters[j, ARB_FIRST_CONTACT] + c, w],
                )
        _st8(arb + AB_SWAPPED, np.uint8(arbiters[j, ARB_SWAPPED]))
        _st32(arb + AB_STAMP, np.uint32(arbiters[j, ARB_STAMP]))
        _st32(arb + AB_STATE, np.uint32(arbiters[j, ARB_STATE]))
        _st8(arb + AB_PROCESS, np.uint8(arbiters[j, ARB_PROCESS]))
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
        if arbiters[j, ARB_PLACE] >= 0:
            _st64(solved_arr + 8 * arbiters[j, ARB_PLACE], arb)
            n_solved += 1
    _st64(cached + HS_POOLED, pooled_bins)
    _st64(cached + HS_ACTIVE, active)
    _st32(cached + HS_ENTRIES, np.uint32(n_arb))
    _st32(solved + AR_NUM, np.uint32(n_solved))
    _st32(space + SP_STAMP, np.uint32(scalars[SC_SPACE_STAMP]))
    _st64(space + SP_CURR_DT, scalars[SC_CURR_DT])
    return status


# ---------------------------------------------------------------------- validation
# A state comes from a snapshot, which a caller can edit (or an unpickled file can carry
# anything), and the restore writes engine memory at the addresses its indices pick: so
# before anything is written every index, count and word it holds is checked against the
# target's shape table and against the structure it describes.  A state that passes
# describes two binary trees over exactly the target's shapes, pairs of their leaves
# listed once each, arbiters of distinct shape pairs with their contacts, and finite
# numbers where the engine holds doubles; nothing it could name lies outside what it
# describes.

VALID = 0
(
    BAD_HEADER,
    BAD_LENGTH,
    BAD_BODIES,
    BAD_SCALAR,
    BAD_BODY_WORD,
    BAD_NODE,
    BAD_TREE,
    BAD_LEAVES,
    BAD_BOX,
    BAD_PAIR,
    BAD_LISTS,
    BAD_ARBITER,
    BAD_CONTACTS,
    BAD_SOLVED,
    BAD_WORD,
) = range(1, 16)
PROBLEMS = {
    BAD_HEADER: "its header is not a packed engine state's",
    BAD_LENGTH: "its length is not what its header says",
    BAD_BODIES: "it holds another number of bodies than the world's",
    BAD_SCALAR: "a scalar (stamp, root, node or solved count) is out of range",
    BAD_BODY_WORD: "a body holds a number that is not finite",
    BAD_NODE: "a tree node names a shape, parent, child or place out of range",
    BAD_TREE: "its trees are not binary trees over their nodes",
    BAD_LEAVES: "its trees' leaves are not exactly the world's shapes",
    BAD_BOX: "a tree node's box is not finite",
    BAD_PAIR: "a broad-phase pair names a node that is not a leaf",
    BAD_LISTS: "the leaves' lists of pairs do not list every pair once",
    BAD_ARBITER: "an arbiter names a shape, count or state out of range, or twice",
    BAD_CONTACTS: "an arbiter's contacts are not its own rows",
    BAD_SOLVED: "the solved list does not match the arbiters placed in it",
    BAD_WORD: "an arbiter or contact holds a number that is not finite",
}
"""What each validation code means, for the one-line refusal."""
MAX_CONTACTS_PER_ARBITER = 2
"""Chipmunk's ``CP_MAX_CONTACTS_PER_ARBITER``."""
MAX_ARBITER_STATE = 4
"""Chipmunk's arbiter states: first collision, normal, ignore, cached, invalidated."""
_U32 = 1 << 32


@jit(inline="always")
def _finite(word: np.int64) -> bool:
    """Whether the double whose bits ``word`` holds is finite (exponent not all ones)."""
    return (word >> np.int64(52)) & np.int64(0x7FF) != np.int64(0x7FF)


@jit()
def validate_state(data: np.ndarray, n_shapes: int, n_dynamic: int, n_bodies: int) -> np.ndarray:
    """[code, where]: ``VALID`` or the first problem found (:data:`PROBLEMS`) and the row
    it was found at, for a state to go into a space of ``n_shapes`` shapes (the first
    ``n_dynamic`` the bodies' circles, in the dynamic tree; the rest static) and
    ``n_bodies`` bodies."""
    out = np.zeros(2, dtype=np.int64)
    size = data.shape[0]
    if size < HEADER + N_SCALARS or data[H_FORMAT] != FORMAT:
        out[0] = BAD_HEADER
        return out
    n_b, n_n, n_p = data[H_BODIES], data[H_NODES], data[H_PAIRS]
    n_a, n_c = data[H_ARBITERS], data[H_CONTACTS]
    for count in (n_b, n_n, n_p, n_a, n_c):
        if count < 0 or count > size:
            out[0] = BAD_HEADER
            return out
    expected = (
        HEADER
        + N_SCALARS
        + n_b * BODY_WORDS
        + n_n * (NODE_COLUMNS + BOX_COLUMNS)
        + n_p * PAIR_COLUMNS
        + 2 * (n_n + 1 + n_p)
        + n_a * (ARBITER_COLUMNS + ARBITER_WORDS)
        + n_c * CONTACT_WORDS
    )
    if expected != size:
        out[0] = BAD_LENGTH
        return out
    if n_b != n_bodies:
        out[0] = BAD_BODIES
        return out
    scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts = unpack(
        data
    )
    n_dyn = scalars[SC_DYN_NODES]
    if (
        scalars[SC_WHOLE] != 1
        or n_dyn < 0
        or n_dyn > n_n
        or scalars[SC_SOLVED] < 0
        or scalars[SC_SOLVED] > n_a
        or not _finite(scalars[SC_CURR_DT])
        or scalars[SC_DYN_FLAGS] < 0
        or scalars[SC_DYN_FLAGS] > 0xFFFF
        or scalars[SC_STATIC_FLAGS] < 0
        or scalars[SC_STATIC_FLAGS] > 0xFFFF
    ):
        out[0] = BAD_SCALAR
        return out
    for s in (SC_SPACE_STAMP, SC_DYN_STAMP, SC_STATIC_STAMP):
        if scalars[s] < 0 or scalars[s] >= _U32:
            out[0] = BAD_SCALAR
            return out
    for b in range(n_b):
        for w in range(BODY_WORDS):
            if not _finite(bodies[b, w]):
                out[0], out[1] = BAD_BODY_WORD, b
                return out
    # Nodes: every index in range and in its own tree.
    for i in range(n_n):
        tree = 0 if i < n_dyn else 1
        lo, hi = (0, n_dyn) if tree == 0 else (n_dyn, n_n)
        shape, parent = nodes[i, NODE_SHAPE], nodes[i, NODE_PARENT]
        bad = nodes[i, NODE_TREE] != tree or shape < -1 or shape >= n_shapes
        bad = bad or parent < -1 or parent >= hi or (parent >= 0 and parent < lo)
        if shape >= 0:
            bad = bad or (shape < n_dynamic) != (tree == 0)
            bad = bad or nodes[i, NODE_STAMP] < 0 or nodes[i, NODE_STAMP] >= _U32
            bad = bad or nodes[i, NODE_PLACE] < 0 or nodes[i, NODE_PLACE] >= hi - lo
        else:
            for child in (nodes[i, NODE_A], nodes[i, NODE_B]):
                bad = bad or child < lo or child >= hi or child == i
            bad = bad or nodes[i, NODE_SHARED] < -1 or nodes[i, NODE_SHARED] > n_bodies
        if bad:
            out[0], out[1] = BAD_NODE, i
            return out
        for w in range(BOX_COLUMNS):
            if not _finite(boxes[i, w]):
                out[0], out[1] = BAD_BOX, i
                return out
    # Trees: from each root every node of the tree exactly once, parents matching.
    seen = np.zeros(n_n, dtype=np.int64)
    stack = np.zeros(n_n + 1, dtype=np.int64)
    for root_at, lo, hi in ((SC_DYN_ROOT, 0, n_dyn), (SC_STATIC_ROOT, n_dyn, n_n)):
        root = scalars[root_at]
        if hi == lo:
            if root != -1:
                out[0] = BAD_SCALAR
                return out
            continue
        if root < lo or root >= hi or nodes[root, NODE_PARENT] != -1:
            out[0] = BAD_TREE
            return out
        top, visited, leaves = 1, 0, 0
        stack[0] = root
        while top > 0:
            top -= 1
            node = stack[top]
            if seen[node]:
                out[0], out[1] = BAD_TREE, node
                return out
            seen[node] = 1
            visited += 1
            if nodes[node, NODE_SHAPE] >= 0:
                leaves += 1
                continue
            for child in (nodes[node, NODE_A], nodes[node, NODE_B]):
                if nodes[child, NODE_PARENT] != node or top >= stack.shape[0]:
                    out[0], out[1] = BAD_TREE, child
                    return out
                stack[top] = child
                top += 1
        if visited != hi - lo or leaves != (hi - lo + 1) // 2 or (hi - lo) % 2 != 1:
            out[0] = BAD_TREE
            return out
    # Leaves: exactly the shapes, each once, each at its own place of its tree's array.
    leaves_dyn = (n_dyn + 1) // 2
    leaves_static = (n_n - n_dyn + 1) // 2
    owner = np.full(n_shapes, -1, dtype=np.int64)
    places = np.zeros(leaves_dyn + leaves_static, dtype=np.int64)
    n_leaves = 0
    for i in range(n_n):
        shape = nodes[i, NODE_SHAPE]
        if shape < 0:
            continue
        n_leaves += 1
        place = nodes[i, NODE_PLACE]
        limit = leaves_dyn if i < n_dyn else leaves_static
        slot = place + (0 if i < n_dyn else leaves_dyn)
        if place >= limit or owner[shape] >= 0 or places[slot]:
            out[0], out[1] = BAD_LEAVES, i
            return out
        owner[shape], places[slot] = i, 1
    if n_leaves != n_shapes:
        out[0] = BAD_LEAVES
        return out
    # Pairs and the leaves' CSR lists: each pair once in its leaf a's and leaf b's list.
    for p in range(n_p):
        a, b = pairs[p, PAIR_LEAF_A], pairs[p, PAIR_LEAF_B]
        if (
            a < 0
            or a >= n_n
            or b < 0
            or b >= n_n
            or nodes[a, NODE_SHAPE] < 0
            or nodes[b, NODE_SHAPE] < 0
            or pairs[p, PAIR_ID] < 0
            or pairs[p, PAIR_ID] >= _U32
        ):
            out[0], out[1] = BAD_PAIR, p
            return out
    for lists, side in ((a_lists, PAIR_LEAF_A), (b_lists, PAIR_LEAF_B)):
        listed = np.zeros(n_p, dtype=np.int64)
        end = n_n + 1 + n_p
        if lists[0] != n_n + 1 or lists[n_n] != end:
            out[0] = BAD_LISTS
            return out
        for i in range(n_n):
            start, stop = lists[i], lists[i + 1]
            if start > stop or start < n_n + 1 or stop > end:
                out[0], out[1] = BAD_LISTS, i
                return out
            if nodes[i, NODE_SHAPE] < 0 and stop != start:
                out[0], out[1] = BAD_LISTS, i
                return out
            for at in range(start, stop):
                p = lists[at]
                if p < 0 or p >= n_p or listed[p] or pairs[p, side] != i:
                    out[0], out[1] = BAD_LISTS, i
                    return out
                listed[p] = 1
        for p in range(n_p):
            if not listed[p]:
                out[0], out[1] = BAD_LISTS, p
                return out
    # Arbiters: shapes in range and distinct pairs, contacts their own consecutive rows.
    n_solved = scalars[SC_SOLVED]
    solved = np.zeros(max(n_solved, 1), dtype=np.int64)
    keys = np.zeros(n_a, dtype=np.int64)
    row = 0
    for j in range(n_a):
        a, b = arbiters[j, ARB_SHAPE_A], arbiters[j, ARB_SHAPE_B]
        count = arbiters[j, ARB_COUNT]
        if (
            a < 0
            or a >= n_shapes
            or b < 0
            or b >= n_shapes
            or a == b
            or count < 0
            or count > MAX_CONTACTS_PER_ARBITER
            or arbiters[j, ARB_SWAPPED] < 0
            or arbiters[j, ARB_SWAPPED] > 1
            or arbiters[j, ARB_PROCESS] < 0
            or arbiters[j, ARB_PROCESS] > 1
            or arbiters[j, ARB_STATE] < 0
            or arbiters[j, ARB_STATE] > MAX_ARBITER_STATE
            or arbiters[j, ARB_STAMP] < 0
            or arbiters[j, ARB_STAMP] >= _U32
        ):
            out[0], out[1] = BAD_ARBITER, j
            return out
        keys[j] = min(a, b) * n_shapes + max(a, b)
        if arbiters[j, ARB_FIRST_CONTACT] != row or row + count > n_c:
            out[0], out[1] = BAD_CONTACTS, j
            return out
        row += count
        place = arbiters[j, ARB_PLACE]
        if place < -1 or place >= n_solved or (place >= 0 and solved[place]):
            out[0], out[1] = BAD_SOLVED, j
            return out
        if place >= 0:
            solved[place] = 1
        for w in range(ARBITER_WORDS):
            if not _finite(arb_words[j, w]):
                out[0], out[1] = BAD_WORD, j
                return out
    if row != n_c:
        out[0] = BAD_CONTACTS
        return out
    for s in range(n_solved):
        if not solved[s]:
            out[0], out[1] = BAD_SOLVED, s
            return out
    ordered = np.sort(keys)
    for j in range(1, n_a):
        if ordered[j] == ordered[j - 1]:
            out[0] = BAD_ARBITER
            return out
    for c in range(n_c):
        for w in range(CONTACT_WORDS - 1):  # the last word is the contact's hash
            if not _finite(contacts[c, w]):
                out[0], out[1] = BAD_WORD, c
                return out
    return out
