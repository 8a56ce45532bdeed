"""One round of moving curves to the group they agree with clearly better.

The association does this twice with different agreements: on every flight with each
pair's own best plane (``associate._reassign``), and on two-pass flights with each
group's own best plane (``pass_regroup.reassign_on_planes``). The round is one; what
differs is passed in."""

from __future__ import annotations

from collections.abc import Callable
from typing import Literal


def move_to_better_groups(curves, groups: list[list[int]],
                          agreement: Callable[..., float],
                          candidates: Callable[[int], list[int]],
                          clashes: Callable[[int, int], bool],
                          compatible: Callable[[list[int]], bool], clear: float,
                          options: int = 1, swaps: bool = False,
                          order: Literal["groups", "curves"] = "groups") -> bool:
    """Each curve ``i`` of group ``gi`` looks at the ``options`` groups ``candidates(gi)``
    it agrees with best (``agreement(i, h)``, px; ties by group index) and moves to the
    first that it agrees with ``clear`` times better than with its own, holds no curve
    that ``clashes`` with it (one photo, one place) and stays ``compatible``. With
    ``swaps``, a group holding one clashing curve ``k`` takes ``i`` in exchange for ``k``
    when that lowers the sum of their agreements ``clear`` times (``agreement(k, gi,
    without=i)``: ``k`` with ``i``'s group less ``i``) and both groups stay compatible.

    ``order``: "groups" visits each group in turn, its curves as they stand when it is
    reached (a curve moved to a later group is visited again there); "curves" visits
    every curve once, by index. ``groups`` is changed in place; returns whether any curve
    moved."""
    group_of = {i: gi for gi, g in enumerate(groups) for i in g}

    def visits():
        if order == "groups":
            for gi in range(len(groups)):
                for i in list(groups[gi]):
                    yield i, gi
        else:
            for i in range(len(curves)):
                yield i, group_of[i]

    moved = False
    for i, gi in visits():
        hs = candidates(gi)
        if not hs:
            continue
        own = agreement(i, gi)
        for other, h in sorted((agreement(i, h), h) for h in hs)[:options]:
            if not other * clear < own:
                break
            rivals = [k for k in groups[h] if clashes(i, k)]
            if not rivals:
                if compatible(groups[h] + [i]):
                    groups[gi].remove(i)
                    groups[h].append(i)
                    group_of[i] = h
                    moved = True
                    break
                continue
            if not swaps or len(rivals) != 1:
                continue
            k = rivals[0]
            stay = own + agreement(k, h)
            swap = other + agreement(k, gi, without=i)
            if swap * clear < stay:
                A = [x for x in groups[gi] if x != i] + [k]
                B = [x for x in groups[h] if x != k] + [i]
                if compatible(A) and compatible(B):
                    groups[gi], groups[h] = A, B
                    group_of[i], group_of[k] = h, gi
                    moved = True
                    break
    return moved
