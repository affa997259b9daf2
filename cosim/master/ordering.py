"""The evaluation order of one communication point: from the FMUs' direct feedthrough
(ModelStructure) and the connections, the get/set calls (Batch) in a topological order of the
variable graph (`evaluation_order`), batched into one call per FMU where the order allows; a
cycle in that graph is an algebraic loop, reported as AlgebraicLoopError naming its variables.
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, Mapping, Sequence

from l1_pneumatic_cosim.master.instance import CosimError


class AlgebraicLoopError(CosimError):
    """The connections and the FMUs' direct feedthrough form a cycle (`loop`: its variables)."""

    def __init__(self, loop: Sequence[str]):
        self.loop = list(loop)
        super().__init__("algebraic loop: " + " -> ".join(self.loop + self.loop[:1]))


# --- the evaluation order -----------------------------------------------------------------------

@dataclass(frozen=True)
class Batch:
    """One FMI call of a communication point: read (`get`) or write (`set`) variables of one FMU."""
    kind: str                 # "get" or "set"
    role: str
    names: tuple[str, ...]

    def __str__(self) -> str:
        return f"{self.kind} {self.role}.{{{', '.join(self.names)}}}"


def split_ref(ref: str) -> tuple[str, str]:
    """("role", "variable") of "role.variable" (CosimError for anything else)."""
    role, sep, name = ref.partition(".")
    if not sep or not role or not name:
        raise CosimError(f"{ref!r} is neither an external signal nor 'role.variable'")
    return role, name


def evaluation_order(feedthrough: Mapping[str, Mapping[str, Sequence[str]]],
                     connections: Sequence[tuple[str, str]], signals: Iterable[str] = (),
                     record: Iterable[str] = (), roles: Sequence[str] | None = None,
                     variables: Mapping[str, Sequence[str]] | None = None) -> list[Batch]:
    """The get/set calls of one communication point, in order.

    feedthrough[role][output] lists the inputs of `role` that `output` depends on directly.
    The variable graph has the connected inputs and the outputs that are connected or recorded
    as nodes, an edge from each connection's source to its target and one from an input to
    every output that depends on it. The calls follow a topological order of that graph,
    batched into one call per FMU where the order allows:

      repeat: take the first FMU (in `roles` order) having an unread output whose inputs can
              all be set now (their sources are signals or outputs already read); set every
              input of that FMU whose source is available (one call), then read all of its
              outputs that have become readable (one call);
      finally set the inputs still unset (their sources have all been read by then).

    So outputs without direct feedthrough are read before anything they feed is set, and an
    output with feedthrough only after the inputs it depends on have their values of t_k.
    If unread outputs remain that no FMU can read, the graph has a cycle: AlgebraicLoopError
    names its variables. Within a call the variables keep the order of `variables[role]`
    (the model's variable order; default: that of `feedthrough`).
    """
    roles = list(roles or feedthrough)
    signals = set(signals)
    rank = {(role, name): i for role, names in (variables or feedthrough).items()
            for i, name in enumerate(names)}
    source, wanted = _graph_nodes(feedthrough, connections, signals, record)
    available = set(signals)                      # sources whose value of t_k is known
    is_set: set[tuple[str, str]] = set()
    unread = set(wanted)

    def settable(role):
        return sorted((i for i in source if i[0] == role and i not in is_set and source[i] in available),
                      key=lambda i: (rank.get(i, len(rank)), i[1]))

    def readable(role):
        return sorted((o for o in unread if o[0] == role and all(
            (role, i) not in source or (role, i) in is_set or source[(role, i)] in available
            for i in feedthrough[role][o[1]])), key=lambda o: (rank.get(o, len(rank)), o[1]))

    batches: list[Batch] = []
    while unread:
        role = next((r for r in roles if readable(r)), None)
        if role is None:
            raise AlgebraicLoopError(_residual_cycle(feedthrough, source, wanted, signals))
        inputs = settable(role)
        if inputs:
            batches.append(Batch("set", role, tuple(n for _, n in inputs)))
            is_set.update(inputs)
        outputs = readable(role)
        batches.append(Batch("get", role, tuple(n for _, n in outputs)))
        unread.difference_update(outputs)
        available.update(f"{r}.{n}" for r, n in outputs)
    for role in roles:
        inputs = settable(role)
        if inputs:
            batches.append(Batch("set", role, tuple(n for _, n in inputs)))
            is_set.update(inputs)
    return batches


def _graph_nodes(feedthrough, connections, signals: set, record) -> tuple[dict, list]:
    """The variable graph's nodes: each connected input with its source ("role.name" or a
    signal), and the outputs to read (connected or recorded), in the order first named."""
    source: dict[tuple[str, str], str] = {}
    wanted: list[tuple[str, str]] = []
    for src, dst in connections:
        source[split_ref(dst)] = src
        if src not in signals and split_ref(src) not in wanted:
            wanted.append(split_ref(src))
    for ref in record:
        role, name = split_ref(ref)
        if name in feedthrough.get(role, {}) and (role, name) not in wanted:
            wanted.append((role, name))
    for role, name in wanted:
        if name not in feedthrough.get(role, {}):
            raise CosimError(f"{role}.{name} is not an output of {role}")
    return source, wanted


def _residual_cycle(feedthrough, source, wanted, signals) -> list[str]:
    """A cycle of the variable graph: Kahn's algorithm strips what can be ordered; every node
    left has a predecessor left, and walking back along those finds the cycle."""
    preds: dict[tuple, set] = {("in", *i): set() for i in source}
    preds.update({("out", *o): set() for o in wanted})
    for i, src in source.items():
        if src not in signals:
            preds[("in", *i)].add(("out", *split_ref(src)))
    for role, name in wanted:
        preds[("out", role, name)].update(("in", role, i) for i in feedthrough[role][name]
                                          if (role, i) in source)
    left = set(preds)
    while True:
        free = {n for n in left if not (preds[n] & left)}
        if not free:
            break
        left -= free
    return _find_cycle(left, preds)


def _find_cycle(nodes: set, preds: Mapping[tuple, set]) -> list[str]:
    """A cycle among `nodes` (each of which has an unresolved predecessor), in flow order."""
    node = min(nodes)
    seen: list[tuple] = []
    while node not in seen:   # walk backwards; every node left has a predecessor left
        seen.append(node)
        node = min(p for p in preds[node] if p in nodes)
    cycle = seen[seen.index(node):]
    cycle.reverse()           # predecessors were followed: flip to source -> target order
    start = min(range(len(cycle)), key=lambda i: (cycle[i][0] != "out", cycle[i]))
    cycle = cycle[start:] + cycle[:start]
    return [f"{role}.{name}" for _, role, name in cycle]

