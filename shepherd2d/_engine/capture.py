"""Reading one episode space's engine state into a packed array (:func:`capture_state`),
and the walks over Chipmunk's trees, lists and hash sets that reading and writing share.

Compiled kernels over raw addresses: every load goes through :mod:`.native` at an offset
of :mod:`.layout`.  A structure that does not read back as expected (a tree with more
nodes than its leaves allow, a list that does not end, a shape the world does not know)
clears the state's ``SC_WHOLE`` flag instead of reading on.
"""

from __future__ import annotations

import numpy as np

from ..compiled import jit
from .layout import (
    AB_A,
    AB_B,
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
    AR_ARR,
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
    BD_BIAS,
    BD_STATE,
    BD_STATE_WORDS,
    BIN_ELT,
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
    HEADER,
    HS_ENTRIES,
    HS_SIZE,
    HS_TABLE,
    INFINITY_WORD,
    N_SCALARS,
    ND_A,
    ND_B,
    ND_BB,
    ND_OBJ,
    ND_PAIRS_B,
    ND_PARENT,
    NODE_A,
    NODE_B,
    NODE_COLUMNS,
    NODE_PARENT,
    NODE_PLACE,
    NODE_SHAPE,
    NODE_SHARED,
    NODE_STAMP,
    NODE_TREE,
    PAIR_COLUMNS,
    PAIR_ID,
    PAIR_LEAF_A,
    PAIR_LEAF_B,
    PR_A,
    PR_B,
    PR_ID,
    REF_DATA,
    REF_HANDLERS,
    REF_TREE_CLASS,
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
    SP_HANDLERS,
    SP_SLEEP,
    SP_STAMP,
    SP_STATIC_SHAPES,
    TH_LEAF,
    TH_NEXT,
    TH_PREV,
    TR_ARRAY,
    TR_FLAGS,
    TR_ROOT,
    TR_STAMP,
)
from .native import ld8 as _ld8
from .native import ld32 as _ld32
from .native import ld64 as _ld64


@jit()
def tree_nodes(tree: int) -> np.ndarray:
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
def index_of(sorted_keys: np.ndarray, order: np.ndarray, key: int) -> int:
    """Position of ``key`` in the array ``sorted_keys`` was sorted from (-1: absent)."""
    i = np.searchsorted(sorted_keys, key)
    if i < sorted_keys.shape[0] and sorted_keys[i] == key:
        return order[i]
    return -1


@jit()
def hash_bins(hashset: int) -> np.ndarray:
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
def list_length(head: int, side: int, limit: int) -> int:
    count = 0
    while head != 0 and count <= limit:
        count += 1
        head = _ld64(head + side + TH_NEXT)
    return count


@jit()
def pack(  # type: ignore[no-untyped-def]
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
    out[H_FORMAT] = FORMAT
    out[H_BODIES], out[H_NODES], out[H_PAIRS] = bodies.shape[0], nodes.shape[0], pairs.shape[0]
    out[H_ARBITERS], out[H_CONTACTS] = arbiters.shape[0], contacts.shape[0]
    at = HEADER
    for part in parts:
        out[at : at + part.shape[0]] = part
        at += part.shape[0]
    return out


@jit()
def unpack(data):  # type: ignore[no-untyped-def]
    """Views of a packed state's sections (see :class:`EngineState`)."""
    n_bodies, n_nodes, n_pairs = data[H_BODIES], data[H_NODES], data[H_PAIRS]
    n_arb, n_contacts = data[H_ARBITERS], data[H_CONTACTS]
    at = HEADER
    scalars = data[at : at + N_SCALARS]
    at += N_SCALARS
    bodies = data[at : at + n_bodies * (BODY_WORDS)].reshape((n_bodies, BODY_WORDS))
    at += n_bodies * (BODY_WORDS)
    nodes = data[at : at + n_nodes * NODE_COLUMNS].reshape((n_nodes, NODE_COLUMNS))
    at += n_nodes * NODE_COLUMNS
    boxes = data[at : at + n_nodes * BOX_COLUMNS].reshape((n_nodes, BOX_COLUMNS))
    at += n_nodes * BOX_COLUMNS
    pairs = data[at : at + n_pairs * PAIR_COLUMNS].reshape((n_pairs, PAIR_COLUMNS))
    at += n_pairs * PAIR_COLUMNS
    a_lists = data[at : at + n_nodes + 1 + n_pairs]
    at += n_nodes + 1 + n_pairs
    b_lists = data[at : at + n_nodes + 1 + n_pairs]
    at += n_nodes + 1 + n_pairs
    arbiters = data[at : at + n_arb * ARBITER_COLUMNS].reshape((n_arb, ARBITER_COLUMNS))
    at += n_arb * ARBITER_COLUMNS
    arb_words = data[at : at + n_arb * ARBITER_WORDS].reshape((n_arb, ARBITER_WORDS))
    at += n_arb * ARBITER_WORDS
    contacts = data[at : at + n_contacts * CONTACT_WORDS].reshape((n_contacts, CONTACT_WORDS))
    return scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts


@jit()
def capture_state(  # type: ignore[no-untyped-def]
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
    bodies = np.zeros((body_ptrs.shape[0], BODY_WORDS), dtype=np.int64)
    for b in range(body_ptrs.shape[0]):
        for w in range(BD_STATE_WORDS):
            bodies[b, w] = _ld64(body_ptrs[b] + BD_STATE + 8 * w)
        for w in range(3):
            bodies[b, BODY_BIAS + w] = _ld64(body_ptrs[b] + BD_BIAS + 8 * w)
    # Trees: dynamic then static, depth first; nodes referenced by index.
    dyn = _ld64(space + SP_DYNAMIC_SHAPES)
    st = _ld64(space + SP_STATIC_SHAPES)
    tree_class = reference[REF_TREE_CLASS]  # pymunk's default tree
    if _ld64(dyn) != tree_class or _ld64(st) != tree_class:
        return np.zeros(HEADER + N_SCALARS + 2, dtype=np.int64)  # "not read back whole"
    dyn_nodes = tree_nodes(dyn)
    st_nodes = tree_nodes(st)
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
    nodes = np.full((n_nodes, NODE_COLUMNS), -1, dtype=np.int64)
    boxes = np.zeros((n_nodes, BOX_COLUMNS), dtype=np.int64)
    n_pairs = 0
    for i in range(n_nodes):
        node = nodes_addr[i]
        nodes[i, NODE_TREE] = 0 if i < n_dyn else 1
        for w in range(4):
            boxes[i, w] = _ld64(node + ND_BB + 8 * w)
        parent = _ld64(node + ND_PARENT)
        if parent != 0:
            nodes[i, NODE_PARENT] = index_of(node_sorted, node_order, parent)
            if nodes[i, NODE_PARENT] < 0:
                ok = False
        obj = _ld64(node + ND_OBJ)
        if obj != 0:
            shape = index_of(shape_sorted, shape_order, obj)
            nodes[i, NODE_SHAPE] = shape if shape >= 0 else -2
            nodes[i, NODE_STAMP] = np.int64(_ld32(node + ND_A))
            nodes[i, NODE_PLACE] = np.int64(_ld32(node + ND_A + 4))
            n_pairs += list_length(_ld64(node + ND_B), PR_A, 1 << 30)
        else:
            nodes[i, NODE_A] = index_of(node_sorted, node_order, _ld64(node + ND_A))
            nodes[i, NODE_B] = index_of(node_sorted, node_order, _ld64(node + ND_B))
            if nodes[i, NODE_A] < 0 or nodes[i, NODE_B] < 0:
                ok = False
            body = _ld64(node + ND_PAIRS_B)
            if body == static_body:
                nodes[i, NODE_SHARED] = body_ptrs.shape[0]
            elif body != 0:
                nodes[i, NODE_SHARED] = -2
                for b in range(body_ptrs.shape[0]):
                    if body_ptrs[b] == body:
                        nodes[i, NODE_SHARED] = b
                if nodes[i, NODE_SHARED] == -2:
                    ok = False
    # Each tree's leaf array must list its leaves at their recorded places.
    for t, tree in ((0, dyn), (1, st)):
        array = _ld64(tree + TR_ARRAY)
        num = np.int64(np.int32(_ld32(array + AR_NUM)))
        items = _ld64(array + AR_ARR)
        for j in range(num):
            i = index_of(node_sorted, node_order, _ld64(items + 8 * j))
            if (
                i < 0
                or nodes[i, NODE_PLACE] != j
                or nodes[i, NODE_TREE] != t
                or nodes[i, NODE_SHAPE] == -1
            ):
                ok = False
    # Pairs: [leaf a, leaf b, id], numbered along the leaves' a-lists; each leaf's
    # a-list and b-list in order (CSR: n + 1 starts, then the items).
    pairs_addr = np.zeros(n_pairs, dtype=np.int64)
    k = 0
    for i in range(n_nodes):
        if nodes[i, NODE_SHAPE] == -1:
            continue
        pair = _ld64(nodes_addr[i] + ND_B)
        while pair != 0 and k < n_pairs:
            pairs_addr[k] = pair
            k += 1
            pair = _ld64(pair + PR_A + TH_NEXT)
    pair_order = np.argsort(pairs_addr)
    pair_sorted = pairs_addr[pair_order]
    pairs = np.zeros((n_pairs, PAIR_COLUMNS), dtype=np.int64)
    for p in range(n_pairs):
        pair = pairs_addr[p]
        pairs[p, PAIR_LEAF_A] = index_of(node_sorted, node_order, _ld64(pair + PR_A + TH_LEAF))
        pairs[p, PAIR_LEAF_B] = index_of(node_sorted, node_order, _ld64(pair + PR_B + TH_LEAF))
        pairs[p, PAIR_ID] = np.int64(_ld32(pair + PR_ID))
    a_lists = np.full(n_nodes + 1 + n_pairs, -1, dtype=np.int64)
    b_lists = np.full(n_nodes + 1 + n_pairs, -1, dtype=np.int64)
    at_a, at_b = n_nodes + 1, n_nodes + 1
    for i in range(n_nodes):
        a_lists[i], b_lists[i] = at_a, at_b
        if nodes[i, NODE_SHAPE] == -1:
            continue
        node = nodes_addr[i]
        pair, prev = _ld64(node + ND_B), 0
        while pair != 0:
            p = index_of(pair_sorted, pair_order, pair)
            if at_a >= a_lists.shape[0] or p < 0 or pairs[p, PAIR_LEAF_A] != i:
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
            p = index_of(pair_sorted, pair_order, pair)
            if at_b >= b_lists.shape[0] or p < 0 or pairs[p, PAIR_LEAF_B] != i:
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
    bins = hash_bins(_ld64(space + SP_CACHED))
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
        a = index_of(shape_sorted, shape_order, _ld64(arb + AB_A))
        b = index_of(shape_sorted, shape_order, _ld64(arb + AB_B))
        if a < 0 or b < 0:
            ok = False
        keys[j] = min(a, b) * n_shapes + max(a, b)
    arb_order = np.argsort(keys)
    # [shape a, shape b, count, swapped, stamp, state, process, list place, first contact]
    arbiters = np.zeros((n_arb, ARBITER_COLUMNS), dtype=np.int64)
    arb_words = np.zeros((n_arb, ARBITER_WORDS), dtype=np.int64)  # e, u, surface_vr, n
    n_contacts = 0
    for j in range(n_arb):
        arb = _ld64(bins[arb_order[j]] + BIN_ELT)
        arbiters[j, ARB_SHAPE_A] = index_of(shape_sorted, shape_order, _ld64(arb + AB_A))
        arbiters[j, ARB_SHAPE_B] = index_of(shape_sorted, shape_order, _ld64(arb + AB_B))
        count = np.int64(np.int32(_ld32(arb + AB_COUNT)))
        if count < 0 or count > 64:
            ok = False
            count = 0
        arbiters[j, ARB_COUNT] = count
        arbiters[j, ARB_SWAPPED] = np.int64(_ld8(arb + AB_SWAPPED))
        arbiters[j, ARB_STAMP] = np.int64(_ld32(arb + AB_STAMP))
        arbiters[j, ARB_STATE] = np.int64(np.int32(_ld32(arb + AB_STATE)))
        arbiters[j, ARB_PROCESS] = np.int64(_ld8(arb + AB_PROCESS))
        arbiters[j, ARB_PLACE] = -1
        for s in range(n_solved):
            if _ld64(solved_arr + 8 * s) == arb:
                arbiters[j, ARB_PLACE] = s
        arbiters[j, ARB_FIRST_CONTACT] = n_contacts
        n_contacts += count
        for w in range(4):
            arb_words[j, w] = _ld64(arb + AB_E + 8 * w)
            if _ld64(arb + AB_HANDLERS + 8 * w) != reference[REF_HANDLERS + w]:
                ok = False  # a collision handler of its own: not restorable elsewhere
        for w in range(2):
            arb_words[j, 4 + w] = _ld64(arb + AB_N + 8 * w)
        if _ld64(arb + AB_DATA) != reference[REF_DATA]:
            ok = False
    placed = np.zeros(n_solved, dtype=np.int64)
    for j in range(n_arb):
        if arbiters[j, ARB_PLACE] >= 0:
            placed[arbiters[j, ARB_PLACE]] += 1
    for s in range(n_solved):
        if placed[s] != 1:
            ok = False  # the last step's list holds an arbiter the cache does not
    contacts = np.zeros((n_contacts, CONTACT_WORDS), dtype=np.int64)
    for j in range(n_arb):
        base = _ld64(_ld64(bins[arb_order[j]] + BIN_ELT) + AB_CONTACTS)
        for c in range(arbiters[j, ARB_COUNT]):
            for w in range(CONTACT_WORDS):
                contacts[arbiters[j, ARB_FIRST_CONTACT] + c, w] = _ld64(
                    base + 8 * (CONTACT_WORDS * c + w)
                )
    for i in range(n_nodes):
        if nodes[i, NODE_SHAPE] == -2:
            ok = False  # a leaf of a shape the world does not know
    scalars = np.zeros(N_SCALARS, dtype=np.int64)
    scalars[SC_SPACE_STAMP] = np.int64(_ld32(space + SP_STAMP))
    scalars[SC_CURR_DT] = _ld64(space + SP_CURR_DT)
    scalars[SC_DYN_STAMP] = np.int64(_ld32(dyn + TR_STAMP))
    scalars[SC_STATIC_STAMP] = np.int64(_ld32(st + TR_STAMP))
    scalars[SC_DYN_ROOT] = index_of(node_sorted, node_order, _ld64(dyn + TR_ROOT))
    scalars[SC_STATIC_ROOT] = index_of(node_sorted, node_order, _ld64(st + TR_ROOT))
    scalars[SC_DYN_NODES] = n_dyn
    scalars[SC_WHOLE] = 1 if ok else 0
    scalars[SC_SOLVED] = n_solved
    scalars[SC_DYN_FLAGS] = np.int64(_ld8(dyn + TR_FLAGS)) | (
        np.int64(_ld8(dyn + TR_FLAGS + 1)) << 8
    )
    scalars[SC_STATIC_FLAGS] = np.int64(_ld8(st + TR_FLAGS)) | (
        np.int64(_ld8(st + TR_FLAGS + 1)) << 8
    )
    return pack(
        scalars, bodies, nodes, boxes, pairs, a_lists, b_lists, arbiters, arb_words, contacts
    )


@jit()
def tree_leaf_shapes(tree: int, shape_ptrs: np.ndarray) -> np.ndarray:
    """Shape-table indices of a tree's leaves, sorted (-1 for a shape not in the table;
    a single -2: the tree did not read back)."""
    order = np.argsort(shape_ptrs)
    sorted_ptrs = shape_ptrs[order]
    all_nodes = tree_nodes(tree)
    if all_nodes.shape[0] > 0 and all_nodes[0] < 0:
        return np.full(1, -2, dtype=np.int64)
    out = np.zeros(all_nodes.shape[0], dtype=np.int64)
    count = 0
    for node in all_nodes:
        obj = _ld64(node + ND_OBJ)
        if obj != 0:
            out[count] = index_of(sorted_ptrs, order, obj)
            count += 1
    return np.sort(out[:count])
