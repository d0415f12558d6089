/* The relation read backwards (certq/abstraction/reverse.py, whose numpy sort is the twin):
 * for each successor id, the pairs that list it, in one of two layouts. Pairs are
 * p = cell * n_in + input; successor ids are the cells, then OUTSIDE (n_cells) and GOAL
 * (n_cells + 1).
 */

#include <stdint.h>

/* The reverse relation in one of two layouts; Reverse in certq/abstraction/reverse.py chooses.
 *
 * Entries: ptr[v] .. ptr[v + 1] of pairs lists the pairs with successor v in increasing order,
 * one per entry of the relation (a repeated successor, repeated), as numpy's sort gives them.
 *
 * Records, by blocks of 64 consecutive pairs: a record (block b, mask m) in ptr[v] .. ptr[v + 1]
 * says that the pairs 64 b + i with bit i of m set list successor v. The pairs of a block have
 * neighbouring cells, hence often the same successors; a record holds the entries of a block
 * for one node, 12 bytes however many.
 */

/* Records and entries of every stride-th block (out[0], out[1]), a sample that estimates how
 * many entries a record holds; last is scratch of n_nodes. */
void sample(int64_t n_pairs, const void *indptr, int64_t wide, const int32_t *indices,
            int64_t n_nodes, int64_t stride, int32_t *last, int64_t *out) {
    for (int64_t v = 0; v < n_nodes; v++) last[v] = -1;
    out[0] = out[1] = 0;
    for (int64_t b = 0; 64 * b < n_pairs; b += stride) {
        const int64_t lo = row(indptr, wide, 64 * b);
        const int64_t hi = row(indptr, wide, 64 * b + 64 < n_pairs ? 64 * b + 64 : n_pairs);
        for (int64_t e = lo; e < hi; e++) {
            out[0] += last[indices[e]] != b;
            last[indices[e]] = (int32_t)b;
        }
        out[1] += hi - lo;
    }
}

/* The entries layout, by a counting sort: one pass counts each node's entries, one writes
 * each pair at its node's cursor (scratch of n_nodes); pending[p] gets the entries of pair p. */
void entries(int64_t n_pairs, const void *indptr, int64_t wide, const int32_t *indices,
             int64_t n_nodes, int64_t *ptr, int64_t *cursor, int32_t *pairs,
             int32_t *pending) {
    const int64_t n_entries = row(indptr, wide, n_pairs);
    for (int64_t v = 0; v <= n_nodes; v++) ptr[v] = 0;
    for (int64_t e = 0; e < n_entries; e++) ptr[indices[e] + 1]++;
    for (int64_t v = 0; v < n_nodes; v++) {
        ptr[v + 1] += ptr[v];
        cursor[v] = ptr[v];
    }
    for (int64_t p = 0; p < n_pairs; p++) {
        const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
        pending[p] = (int32_t)(hi - lo);
        for (int64_t e = lo; e < hi; e++) pairs[cursor[indices[e]]++] = (int32_t)p;
    }
}

/* The records layout in two steps.
 *
 * records() runs over the blocks in order and, per block, ORs each entry's bit into mask[v]
 * (scratch of n_nodes words) and lists the nodes it touched in touched (n_nodes + 1: its
 * branch-free write goes one past the last node when a block touches every node); it writes
 * the block's records in that order to node and bits (at most one per entry) and their end to
 * ends[b], counts them per node in ptr[v + 1] and writes each pair's number of distinct
 * successors to pending. Returns the number of records. */
int64_t records(int64_t n_pairs, const void *indptr, int64_t wide, const int32_t *indices,
                int64_t n_nodes, uint64_t *mask, int32_t *touched, int64_t *ptr,
                int32_t *pending, int32_t *node, uint64_t *bits, int64_t *ends) {
    for (int64_t v = 0; v < n_nodes; v++) mask[v] = 0;
    for (int64_t v = 0; v <= n_nodes; v++) ptr[v] = 0;
    int64_t n_records = 0;
    for (int64_t b = 0; 64 * b < n_pairs; b++) {
        const int64_t first = 64 * b, end = first + 64 < n_pairs ? first + 64 : n_pairs;
        int64_t n = 0;
        for (int64_t p = first; p < end; p++) {
            const int64_t i = p - first;
            const int64_t lo = row(indptr, wide, p), hi = row(indptr, wide, p + 1);
            int64_t repeats = 0;
            for (int64_t e = lo; e < hi; e++) {
                const int32_t v = indices[e];
                const uint64_t m = mask[v];
                touched[n] = v;  /* kept only if v is new to this block: no branch */
                n += m == 0;
                repeats += (m >> i) & 1;
                mask[v] = m | (uint64_t)1 << i;
            }
            pending[p] = (int32_t)(hi - lo - repeats);
        }
        for (int64_t k = 0; k < n; k++) {
            const int32_t v = touched[k];
            ptr[v + 1]++;
            node[n_records] = v;
            bits[n_records++] = mask[v];
            mask[v] = 0;
        }
        ends[b] = n_records;
    }
    for (int64_t v = 0; v < n_nodes; v++) ptr[v + 1] += ptr[v];
    return n_records;
}

/* The records grouped by node (a counting sort: block order is kept), into block and bits;
 * cursor is scratch of n_nodes. */
void place(int64_t n_blocks, int64_t n_nodes, const int64_t *ptr, int64_t *cursor,
           const int32_t *node, const uint64_t *from_bits, const int64_t *ends, int32_t *block,
           uint64_t *bits) {
    for (int64_t v = 0; v < n_nodes; v++) cursor[v] = ptr[v];
    for (int64_t b = 0, r = 0; b < n_blocks; b++) {
        for (; r < ends[b]; r++) {
            const int64_t at = cursor[node[r]]++;
            block[at] = (int32_t)b;
            bits[at] = from_bits[r];
        }
    }
}
