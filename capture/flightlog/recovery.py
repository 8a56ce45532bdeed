"""What a reader kept of a cut or damaged flight log, and what it lost."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

from .scan import Damage, ScanEnd


@dataclass(frozen=True)
class Recovery:
    """What a reader could keep of a file that was cut (writer killed, disk full) or
    damaged (bytes in the middle that do not read back: a failing card, a bad copy).

    ``cut``: the file ends before its footer. ``damage``: every region skipped (or
    read despite a hit field: ``repaired``). ``kind``: "cut", "damaged" or
    "damaged and cut". ``photos_lost``: photos the damage took, where known (from
    the summary's message counts, or from the gap in ``seq`` around each region);
    ``lost_seqs`` their sequence numbers where the gaps tell.
    """

    reason: str
    file_bytes: int
    kept_bytes: int
    last_message_ns: int | None
    approx_lost_s: float | None
    cut: bool = True
    damage: tuple[Damage, ...] = ()
    summary: str = "missing"
    photos_lost: int | None = None
    lost_seqs: tuple[int, ...] = ()
    cut_bytes: int = 0

    @property
    def lost_bytes(self) -> int:
        return self.file_bytes - self.kept_bytes

    @property
    def damaged(self) -> bool:
        return bool(self.damage)

    @property
    def kind(self) -> str:
        if self.damage and self.cut:
            return "damaged and cut"
        return "damaged" if self.damage else "cut"


def make_recovery(end: ScanEnd, first_ns: Iterable[int], last_ns: int | None,
                  photos_read: int, image_topic: str) -> Recovery:
    """The :class:`Recovery` of a scan that ended cut or found damage.

    ``first_ns``: each topic's first log time; ``last_ns``: the last message's;
    ``photos_read``: photos kept (compared with the summary's count where it has one).
    """
    first = list(first_ns)
    approx = None
    cut_bytes = end.file_bytes - end.cut_at if end.cut_at is not None else 0
    if end.cut and first and last_ns is not None and last_ns > min(first) and \
            end.complete_bytes > 0:
        rate = end.complete_bytes / ((last_ns - min(first)) / 1e9)  # bytes per second
        approx = cut_bytes / rate if rate > 0 else None
    damaged_s = sum((d.after_ns - d.before_ns) / 1e9 for d in end.damage
                    if not d.repaired and d.after_ns is not None and d.before_ns is not None)
    if damaged_s:
        approx = (approx or 0.0) + damaged_s
    lost_seqs = tuple(sorted({s for d in end.damage for s in d.lost_seqs}))
    photos_lost: int | None = len(lost_seqs) if lost_seqs or not end.damage else None
    stats = end.summary.statistics if end.summary is not None else None
    if stats is not None and end.summary is not None:
        image_ids = [c.id for c in end.summary.channels.values()
                     if c.topic == image_topic]
        if image_ids:
            written = sum(stats.channel_message_counts.get(i, 0) for i in image_ids)
            photos_lost = max(0, written - photos_read)
    if all(d.repaired for d in end.damage) and not end.cut:
        photos_lost = 0
    lost = sum(d.lost_bytes for d in end.damage) + cut_bytes
    parts = []
    if end.damage:
        first_bad = min(end.damage, key=lambda d: d.start)
        parts.append(f"damaged: {len(end.damage)} region(s), the first at byte "
                     f"{first_bad.start} ({first_bad.detail})")
    if end.cut:
        parts.append(end.reason)
    return Recovery("; ".join(parts), end.file_bytes, end.file_bytes - lost, last_ns, approx,
                    cut=end.cut, damage=tuple(end.damage), summary=end.summary_state,
                    photos_lost=photos_lost, lost_seqs=lost_seqs, cut_bytes=cut_bytes)
