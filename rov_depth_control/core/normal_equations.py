"""
Alg. 3's linear algebra (Eqs. 9-10): the LDL^T solve, one vehicle's window sums.

Both serve floats (one vehicle) with straight-line code generated once per n,
performing the batch's operations in the batch's order, so that a batch's
results are its single vehicles' bit for bit.
"""

from __future__ import annotations

import functools
import math
from typing import Any, Callable, Dict, List, NamedTuple, Tuple

from .elementwise import ScalarOps


def ldl_solve(ops, a, b) -> List[Any]:
    """
    Return x with a x = b for a symmetric positive definite a, by LDL^T.

    a = L D L^T with L unit lower triangular and D diagonal: Cholesky's
    factorization without its square roots. Each pivot d_j is inverted once
    and multiplied (n divisions where Cholesky takes n(n + 3)/2 and n square
    roots; on a batch the divider is what bounds the solve). ``a`` is n rows of
    n entries (the lower triangle is read) and ``b`` n entries, each a float
    (one vehicle) or an array of shape (B,) (a batch, one system per element):
    the same operations in the same order either way, all correctly rounded, so
    a batch's solutions are its single vehicles' bit for bit. A pivot that is
    not positive (a not positive definite, or NaN) gives NaN. Floats go to the
    same solve written out for n (:func:`_float_solver`).
    """
    if ops is ScalarOps:
        return _float_solver(len(b))(a, b)
    return ldl_loop(ops, a, b)


def ldl_loop(ops, a, b) -> List[Any]:
    """:func:`ldl_solve` as loops over the entries, with ``ops``' functions."""
    n = len(b)
    w = [[None] * n for _ in range(n)]  # W = L D, on and below the diagonal (w[j][j] = d_j)
    low = [[None] * n for _ in range(n)]  # L, below the diagonal
    inv = [None] * n  # 1 / d_j
    for j in range(n):
        for i in range(j, n):  # a_ij = sum over k <= j of W_ik L_jk, with L_jj = 1
            s = a[i][j]
            for k in range(j):
                s = s - w[i][k] * low[j][k]
            w[i][j] = s
        inv[j] = ops.reciprocal_positive(w[j][j])
        for i in range(j + 1, n):
            low[i][j] = w[i][j] * inv[j]
    y = [None] * n
    for i in range(n):  # L y = b
        s = b[i]
        for k in range(i):
            s = s - low[i][k] * y[k]
        y[i] = s
    x = [None] * n
    for i in reversed(range(n)):  # D L^T x = y
        s = y[i] * inv[i]
        for k in range(i + 1, n):
            s = s - low[k][i] * x[k]
        x[i] = s
    return x


@functools.lru_cache(maxsize=None)
def _float_solver(n: int) -> Callable[[List[List[float]], List[float]], List[float]]:
    """
    Return :func:`ldl_loop` on floats for an n x n system, as straight-line code.

    Every entry is one expression of local names in the loop's order: Python
    evaluates ``s - p - q`` as ``(s - p) - q``, and ``1.0 / s if s > 0.0 else
    nan`` is ``ScalarOps.reciprocal_positive``. Without the loops' indexing and
    calls a 7 x 7 solve takes about a fifth of the loops' time.
    """
    def chain(first, terms):
        return first + ''.join(f' - {p} * {q}' for p, q in terms)

    lines = ['def solve(a, b):']
    lines += [f'    {", ".join(f"a{i}_{j}" for j in range(n))}, = a[{i}]' for i in range(n)]
    lines.append(f'    {", ".join(f"b{i}" for i in range(n))}, = b')
    for j in range(n):  # column j of W, its pivot's reciprocal, then column j of L
        for i in range(j, n):
            terms = [(f'w{i}_{k}', f'l{j}_{k}') for k in range(j)]
            lines.append(f'    w{i}_{j} = {chain(f"a{i}_{j}", terms)}')
        lines.append(f'    v{j} = 1.0 / w{j}_{j} if w{j}_{j} > 0.0 else nan')
        lines += [f'    l{i}_{j} = w{i}_{j} * v{j}' for i in range(j + 1, n)]
    for i in range(n):  # L y = b
        lines.append(f'    y{i} = {chain(f"b{i}", [(f"l{i}_{k}", f"y{k}") for k in range(i)])}')
    for i in reversed(range(n)):  # D L^T x = y
        terms = [(f'l{k}_{i}', f'x{k}') for k in range(i + 1, n)]
        lines.append(f'    x{i} = {chain(f"y{i} * v{i}", terms)}')
    lines.append(f'    return [{", ".join(f"x{i}" for i in range(n))}]')
    scope = {'nan': math.nan}
    exec(compile('\n'.join(lines), f'<ldl_solve n={n}>', 'exec'), scope)
    return scope['solve']


class WindowSums(NamedTuple):
    """
    RbfPseudoinverse's window sums of one vehicle, entry by entry on floats.

    The entries are those the solve reads: the lower triangle of G^T G and
    G^T f, row by row (``size`` of them). Each function is straight-line code
    of the batch's operations on those entries (:func:`window_sums`).
    """

    size: int
    products: Callable[[List[float], float], List[float]]  # a row's x_i x_c
    update: Callable[[List[float], List[float], List[float]], List[float]]  # (s - out) + in
    system: Callable[[List[float], List[float]], Tuple[List[List[float]], List[float]]]
    lower: Callable[[List[List[float]]], List[float]]  # a matrix's lower triangle
    full: Callable[[List[float]], List[List[float]]]  # [G^T G | G^T f], mirrored


@functools.lru_cache(maxsize=None)
def window_sums(n: int) -> WindowSums:
    """Return the :class:`WindowSums` of n weights, generated once per n."""
    entries = [(i, c) for i in range(n) for c in [*range(i + 1), n]]
    index = {e: k for k, e in enumerate(entries)}
    xs = ', '.join(f'x{i}' for i in range(n))
    names = ', '.join(f's{k}' for k in range(len(entries)))

    def entry(i, c):  # the sum of entry (i, c) of the symmetric matrix
        return f's{index[(i, c) if c <= i or c == n else (c, i)]}'

    lower = [(i, j) for i in range(n) for j in range(i + 1)]
    lines = [
        'def products(phi, t):',
        f'    {xs}, = phi',
        f'    x{n} = t',
        '    return [' + ', '.join(f'x{i} * x{c}' for i, c in entries) + ']',
        'def update(sums, leaving, entering):',
        f'    {names}, = sums',
        f'    {names.replace("s", "o")}, = leaving',
        f'    {names.replace("s", "p")}, = entering',
        '    return [' + ', '.join(f'(s{k} - o{k}) + p{k}' for k in range(len(entries))) + ']',
        'def system(sums, reg):',
        f'    {names}, = sums',
        f'    {", ".join(f"r{i}_{j}" for i, j in lower)}, = reg',
        *[f'    a{i}_{j} = s{index[(i, j)]} + r{i}_{j}' for i, j in lower],
        '    return [' + ', '.join(
            '[' + ', '.join(f'a{max(i, j)}_{min(i, j)}' for j in range(n)) + ']'
            for i in range(n)) + '], [' + ', '.join(entry(i, n) for i in range(n)) + ']',
        'def lower(m):',
        '    return [' + ', '.join(f'm[{i}][{j}]' for i, j in lower) + ']',
        'def full(sums):',
        f'    {names}, = sums',
        '    return [' + ', '.join(
            '[' + ', '.join(entry(i, c) for c in range(n + 1)) + ']' for i in range(n)) + ']',
    ]
    scope: Dict[str, Any] = {}
    exec(compile('\n'.join(lines), f'<window sums n={n}>', 'exec'), scope)
    return WindowSums(len(entries), *(scope[f] for f in WindowSums._fields[1:]))
