"""
The estimators' steps (Eq. 11, Algs. 1-3, the baselines) as vector code over a group of seeds.

The kernel's seeds are innermost (an entry of every seed's window sums is one
row of an array). A group of ``WIDTH`` seeds does a whole step in registers,
as straight-line vector code, from the sample to the clipped weights and
d_hat: :func:`estimator_step` and :func:`pinv_step`.

The code is the core's own. Each estimator's class runs its own methods
(:meth:`~rov_depth_control.core.estimator_base.Estimator.step`, its
``features`` and ``train``; :func:`~rov_depth_control.core.training.sample`
before them) on an object of that class whose weights, floats and tables
are the group's vector values (:func:`_traced`): their arithmetic and their
``ops`` (:class:`.vector_ir.VectorOps`) emit the instructions, when the
kernel compiles. What the estimators read besides their weights they declare
by name (RUN_VALUES, RUN_TABLES): the kernel's record and tables of the same
names. Only the pseudoinverse's window sums are this module's
(:func:`_trained`); its solve is the core's
:func:`~rov_depth_control.core.normal_equations.ldl_loop`. Every operation
is correctly rounded and in the core's order (no fused multiply-add, no
fast-math flags), so each seed gets the core's bits. One intrinsic serves
every network size up to :data:`MAX_UNKNOWNS` (a switch on n); larger
networks fly the numpy engine (compiled.supported).
"""
from __future__ import annotations

from typing import NamedTuple

# jit first: it sets numba's cache (NUMBA_CACHE_DIR, its locator) before numba is imported.
from .jit import inline
from ..core.normal_equations import ldl_loop
from llvmlite import ir  # noqa: I100, I201
from numba.core import cgutils, types  # noqa: I100
from numba.extending import intrinsic  # noqa: I100

from .vector_ir import Group, per_size, Vector, VectorOps  # noqa: I100
from . import subset  # noqa: I100
from ..core import elementwise, estimators, law, training  # noqa: I100
from .subset import sized  # noqa: I100

# Systems of up to this many unknowns are emitted (the paper's RBF network has 7);
# each size adds to the kernels' first compile.
MAX_UNKNOWNS = 8
# Seeds per group: two AVX2 registers of 4 float64, two independent chains per operation.
WIDTH = 8
_VECTOR = ir.VectorType(ir.DoubleType(), WIDTH)


def _entries(n: int):
    """Return the window sums' entries the solve reads: G^T G's lower triangle, G^T f."""
    return [(i, c) for i in range(n) for c in [*range(i + 1), n]]


def _trained(group: Group, n, slot, window, rows, entering, normal, reg):
    """Return the solution of one training step of n weights (the window's sums, their solve)."""
    builder = group.builder
    entries = _entries(n)
    wrapped = builder.icmp_signed('==', slot, ir.Constant(slot.type, 0))
    with builder.if_else(wrapped) as (wrap, replace):
        with wrap:  # every entry's sum over the slots, in slot order
            for i, x in enumerate(entering):
                group.store(x, rows, 0, i)
            sums = {}
            for i, c in entries:
                sums[i, c] = cgutils.alloca_once(builder, group.type)
                builder.store((entering[i] * entering[c]).value, sums[i, c])
            one = ir.Constant(slot.type, 1)
            with cgutils.for_range_slice(builder, one, window, one) as (q, _):
                row = [group.load(rows, q, i) for i in range(n + 1)]
                for i, c in entries:
                    total = Vector(builder, builder.load(sums[i, c])) + row[i] * row[c]
                    builder.store(total.value, sums[i, c])
            for i, c in entries:
                group.store(Vector(builder, builder.load(sums[i, c])), normal, i, c)
        with replace:  # the leaving row's products out, the entering row's in
            leaving = [group.load(rows, slot, i) for i in range(n + 1)]
            for i, c in entries:
                s = group.load(normal, i, c)
                group.store((s - leaving[i] * leaving[c]) + entering[i] * entering[c],
                            normal, i, c)
            for i, x in enumerate(entering):
                group.store(x, rows, slot, i)
    # normal_equations.ldl_solve on normal[:, :n] + reg (Eq. 9), rhs normal[:, n]
    a = [[group.load(normal, i, j) + group.splat(reg, i, j) if j <= i else None
          for j in range(n)] for i in range(n)]
    return ldl_loop(VectorOps(builder, group.type), a,
                    [group.load(normal, i, n) for i in range(n)])


class Table:
    """A table of the estimator (RUN_TABLES) in the kernel: an array argument, or its splats."""

    def __init__(self, group: Group, array, length: int = 0):
        self.group, self.array, self.length = group, array, length

    def __iter__(self):
        # Iterated (the RBF centres): each entry in every lane; length n, the size emitted.
        return (self.group.splat(self.array, i) for i in range(self.length))

    def __len__(self):
        return self.length


class _Ref(NamedTuple):
    """The reference the estimator's sample reads (training.sample): z_d, z_dot_d."""

    z: Vector
    z_dot: Vector


def _floats(obj, group: Group, values, record) -> None:
    """Set obj's RUN_VALUES from the kernel's record: each field in every lane."""
    builder = group.builder
    for name in elementwise.run_values(type(obj))[0]:
        ty, offset = values.fields[name][0], values.offset(name)
        pointer = cgutils.get_record_member(builder, record, offset,
                                            group.context.get_data_type(ty))
        setattr(obj, name, Vector(builder, group.splat_value(builder.load(pointer))))


def _traced(cls, group: Group, n: int, values, record, tables, weights):
    """
    Return an estimator of class ``cls`` whose state is the group's vector values.

    Its floats (RUN_VALUES) are the fields of the same names of the kernel's
    record, its tables (RUN_TABLES) the kernel's arrays of the same names,
    its weights the group's entries of ``weights``: the class's own methods
    then emit its operations for every lane.
    """
    est = object.__new__(cls)
    builder = group.builder
    est.__dict__.update(ops=VectorOps(builder, group.type, group), batch=group.type.count,
                        rejected=0, n_weights=n,
                        weights=[group.load(weights, i) for i in range(n)])
    _floats(est, group, values, record)
    for name in elementwise.run_values(cls)[1]:
        setattr(est, name, Table(group, tables[name], n))
    return est


def _sample(group: Group, inputs, reference, model):
    """Return training.sample of the group's row (z, z_dot, z_ddot, thrust) of ``inputs``."""
    z, z_dot, z_ddot, thrust = (group.load(inputs, i) for i in range(4))
    ref = _Ref(group.splat(reference, 0), group.splat(reference, 1))
    mass, lam = group.splat(model, 0), group.splat(model, 1)
    return training.sample(z, z_dot, z_ddot, ref, thrust, mass, lam)


def _emit_pinv(group: Group, n, slot, window, inputs, reference, model, values, record,
               tables, rows, normal, reg, weights, check, d_hat):
    """Emit Alg. 3's whole step for the group: RbfPseudoinverse's own, but its solve's sums."""
    builder = group.builder
    zero = group.type(None)
    est = _traced(estimators.RbfPseudoinverse, group, n, values, record, tables, weights)
    phi, tg, ok = est.sample(_sample(group, inputs, reference, model))
    x = _trained(group, n, slot, window, rows, phi + [tg], normal, reg)
    # The solution is the new weights where all its entries are finite: x * 0.0 is
    # 0 for a finite x and NaN otherwise, so one sum tells.
    sum_zero = Vector(builder, zero)
    for xi in x:
        sum_zero = sum_zero + xi * 0.0
    group.store(sum_zero, check)
    solved = builder.fcmp_ordered('==', sum_zero.value, zero)
    # The old weights loaded here, after the solve's branches, not kept live across them.
    est.weights = [Vector(builder, builder.select(solved, xi.value, group.load(weights, i).value))
                   for i, xi in enumerate(x)]
    _store(group, est, est.estimate(phi, ok), weights, d_hat)


def _store(group: Group, est, estimate: Vector, weights, d_hat) -> None:
    """Store the traced estimator's weights and its estimate."""
    for i, w in enumerate(est.weights):
        group.store(w, weights, i)
    group.store(estimate, d_hat)


def _arrays(names, args):
    """Return the kernel's tables by their names (TABLES) from the intrinsic's arguments."""
    return dict(zip(names, args))


# The tables a traced estimator may read, in the intrinsics' argument order.
TABLES = ('centers', 'q_pow', 'r_limits')


@intrinsic
def pinv_step(typingctx, n, slot, window, inputs, reference, model, record, centers, q_pow,
              r_limits, rows, normal, reg, weights, check, d_hat, b):
    """
    Do Alg. 3's whole step for the seeds b .. b + WIDTH - 1 (kernel_estimators.estimate).

    inputs (4, B): the sample's z, z_dot, z_ddot and thrust; reference (2,):
    z_d, z_dot_d of the tick; model (2,): m and lambda; record: the
    estimator's floats by name (RUN_VALUES); centers, q_pow, r_limits: its
    tables (RUN_TABLES). rows (N, n + 1, B): the window, the entering sample
    stored at ``slot``; normal (n, n + 1, B): the running sums (the lower
    triangle and the right-hand side); reg (n, n). weights (n, B): kept where
    the solution is not finite, then clipped. Out: check (B,) 0 where the
    solution is finite; d_hat (B,) the estimate, NaN for a sample that is not
    finite. n up to MAX_UNKNOWNS, else nothing is done. B: :func:`padded`.
    """
    sig = types.void(n, slot, window, inputs, reference, model, record, centers, q_pow,
                     r_limits, rows, normal, reg, weights, check, d_hat, b)

    def codegen(context, builder, signature, args):
        n_v, slot_v, window_v, inputs_v, reference_v, model_v, record_v, *rest = args
        tables = _arrays(TABLES, rest[:3])
        rows_v, normal_v, reg_v, weights_v, check_v, d_hat_v, b_v = rest[3:]
        group = Group(context, builder, signature.args, args, _VECTOR, b_v)
        per_size(builder, n_v, MAX_UNKNOWNS, lambda size: _emit_pinv(
            group, size, slot_v, window_v, inputs_v, reference_v, model_v, record, record_v,
            tables, rows_v, normal_v, reg_v, weights_v, check_v, d_hat_v))
        return context.get_dummy_value()

    return sig, codegen


def traced_kinds():
    """
    Return the estimators whose own step the kernel runs on a group of seeds, in id order.

    Every estimator whose class declares itself COMPILED (the built-in ones),
    installed plugins' included where their step passes
    :func:`.subset.refusal`, but the pseudoinverse (:func:`pinv_step`: its
    window sums are the kernel's).
    """
    return tuple(k for k in subset.compiled_kinds() if k != 'rbf_pinv')


@intrinsic
def estimator_step(typingctx, est_id, n, started, length, inputs, reference, model, record,
                   centers, q_pow, r_limits, weights, state, d_hat, b):
    """
    Do one step of estimator ``est_id`` (traced_kinds) for the seeds b .. b + WIDTH - 1.

    The estimator's own :meth:`~rov_depth_control.core.estimator_base.Estimator.step`
    on :func:`_sample`'s input, its floats and tables by name
    (:func:`pinv_step`'s arguments); weights (n, B) updated; d_hat (B,) the
    estimate. n up to MAX_UNKNOWNS where the network's size varies. An
    estimator that carries state (RUN_STATE) has it in ``state``
    (STATE_ROWS, B), its own reset() at its first step (``started`` 0), and
    its RUN_LENGTH (``length``, up to MAX_LENGTH) as the instance's.
    """
    sig = types.void(est_id, n, started, length, inputs, reference, model, record, centers,
                     q_pow, r_limits, weights, state, d_hat, b)
    kinds = traced_kinds()

    def codegen(context, builder, signature, args):
        id_v, n_v, started_v, length_v, inputs_v, reference_v, model_v, record_v, *rest = args
        tables = _arrays(TABLES, rest[:3])
        weights_v, state_v, d_hat_v, b_v = rest[3:]
        group = Group(context, builder, signature.args, args, _VECTOR, b_v)

        def emit(cls, size, length=None):
            est = _traced(cls, group, size, record, record_v, tables, weights_v)
            if length is not None:
                setattr(est, cls.RUN_LENGTH, length)

            def tick():
                _store(group, est, cls.step(est, _sample(group, inputs_v, reference_v,
                                                         model_v)), weights_v, d_hat_v)
            if elementwise.run_state(cls):
                _stateful(cls, est, group, started_v, state_v, STATE_ROWS, tick)
            else:
                tick()

        def sizes(cls, length=None):
            if sized(cls):  # n is the instance's: each size
                per_size(builder, n_v, MAX_UNKNOWNS,
                         lambda size: emit(cls, size, length))
            else:
                emit(cls, cls.n_weights, length)

        end = builder.append_basic_block('estimated')
        switch = builder.switch(id_v, end)
        for kind in kinds:
            cls = estimators.registry()[kind]
            block = builder.append_basic_block(kind)
            switch.add_case(ir.Constant(id_v.type, ESTIMATOR_IDS[kind]), block)
            with builder.goto_block(block):
                if getattr(cls, 'RUN_LENGTH', None):  # each length the instance may have
                    per_size(builder, length_v, MAX_LENGTH,
                             lambda length, c=cls: sizes(c, length), smallest=0)
                else:
                    sizes(cls)
                builder.branch(end)
        builder.position_at_end(end)
        return context.get_dummy_value()

    return sig, codegen


# The largest RUN_LENGTH emitted (INDI's delay: 0.1 s at 200 Hz, the scenarios' longest; each
# length emitted costs ~0.25 s of the kernels' compile); longer flies numpy.
MAX_LENGTH = 20
# Rows of an estimator's per-seed state (RUN_STATE) the kernel keeps: INDI's
# model thrust and its MAX_LENGTH + 1 delayed thrusts.
STATE_ROWS = MAX_LENGTH + 2


# Rows of the laws' per-seed state (RUN_STATE) the kernel keeps.
LAW_STATE_ROWS = 8


class _Reference(NamedTuple):
    """The reference a law reads: z_d, z_dot_d, z_ddot_d (trajectory.Reference's fields)."""

    z: Vector
    z_dot: Vector
    z_ddot: Vector


def _state_values(value):
    """Return a state attribute's per-seed values as a list (a tuple's entries, or itself)."""
    return list(value) if isinstance(value, tuple) else [value]


def _stateful(cls, obj, group: Group, started, state, limit: int, tick) -> None:
    """
    Emit ``tick()`` on ``obj`` with its per-seed state: its own reset at the first, else loaded.

    At the first tick (``started`` 0) the class's own reset() gives the
    state; after it, the state attributes (RUN_STATE) are the group's rows of
    ``state``, shaped as the first tick left them (a value, or a tuple of
    values). Each attribute's values are stored back after ``tick()``;
    ``limit``: the rows there are.
    """
    builder = group.builder
    names = elementwise.run_state(cls)
    shapes = {}
    before = dict(obj.__dict__)  # each branch starts from it: no value of the other's

    def once(first: bool):
        obj.__dict__.clear()
        obj.__dict__.update(before)
        if first:
            cls.reset(obj)
        else:
            row = 0
            for name in names:
                size, is_tuple = shapes[name]
                got = [group.load(state, row + i) for i in range(size)]
                setattr(obj, name, tuple(got) if is_tuple else got[0])
                row += size
        tick()
        row = 0
        for name in names:
            value = getattr(obj, name)
            shapes[name] = (len(_state_values(value)), isinstance(value, tuple))
            for i, v in enumerate(_state_values(value)):
                group.store(v, state, row + i)
            row += len(_state_values(value))
        if row > limit:
            raise ValueError(f'{getattr(cls, "name", cls.__name__)} carries {row} state rows, '
                             f'more than {limit}')

    is_first = builder.icmp_signed('==', started, ir.Constant(started.type, 0))
    with builder.if_else(is_first) as (first, then):
        with first:
            once(True)  # the first: its shapes for the next
        with then:
            once(False)


def _emit_law(cls, group: Group, started, inputs, reference, values, record, state, out):
    """Emit one tick of law ``cls`` for the group: its own reset (first tick) and control."""
    builder = group.builder
    law_ = object.__new__(cls)
    law_.__dict__.update(ops=VectorOps(builder, group.type, group), batch=group.type.count)
    _floats(law_, group, values, record)
    z, z_dot, z_ddot, d_hat = (group.load(inputs, i) for i in range(4))
    ref = _Reference(*(group.splat(reference, i) for i in range(3)))
    _stateful(cls, law_, group, started, state, LAW_STATE_ROWS,
              lambda: group.store(cls.control(law_, z, z_dot, ref, d_hat, z_ddot), out))


@intrinsic
def law_step(typingctx, law_id, started, inputs, reference, record, state, out, b):
    """
    Do one control tick of law ``law_id`` (LAW_IDS) for the seeds b .. b + WIDTH - 1.

    The law's own control() (core/law.py, core/ardusub.py) on inputs (4, B):
    the reported z, z_dot, z_ddot and d_hat; reference (3,): z_d, z_dot_d,
    z_ddot_d; record: the laws' floats by name (RUN_VALUES); state
    (LAW_STATE_ROWS, B): its per-seed state (RUN_STATE), read where
    ``started`` (after the first tick), written always; out (B,): u.
    """
    sig = types.void(law_id, started, inputs, reference, record, state, out, b)

    def codegen(context, builder, signature, args):
        id_v, started_v, inputs_v, reference_v, record_v, state_v, out_v, b_v = args
        group = Group(context, builder, signature.args, args, _VECTOR, b_v)
        end = builder.append_basic_block('controlled')
        switch = builder.switch(id_v, end)
        for name, cls in law.LAWS.items():
            block = builder.append_basic_block(name)
            switch.add_case(ir.Constant(id_v.type, LAW_IDS[name]), block)
            with builder.goto_block(block):
                _emit_law(cls, group, started_v, inputs_v, reference_v, record, record_v,
                          state_v, out_v)
                builder.branch(end)
        builder.position_at_end(end)
        return context.get_dummy_value()

    return sig, codegen


# The kernel's law ids: the core's registry's built-in laws, in its order.
LAW_IDS = {name: i for i, name in enumerate(law.LAWS)}

# The kernel's estimator ids: the traced ones, then the pseudoinverse.
ESTIMATOR_IDS = {k: i for i, k in enumerate((*traced_kinds(), 'rbf_pinv'))}


@inline
def padded(n_lanes):
    """Return n_lanes rounded up to whole groups: the lanes of the arrays the groups use."""
    # The lanes beyond the seeds' hold finite values (zeros in, their results out),
    # which nothing reads back.
    return (n_lanes + WIDTH - 1) // WIDTH * WIDTH
