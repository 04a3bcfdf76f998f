"""Published data set versions: every fingerprint a benchmark data set has had, oldest first.

A change of what a build writes (simulator, filter, labels) moves the fingerprint; the data set
then gets a new version and the old fingerprints stay listed here, so that a store, an entry of
the leaderboard or a checkpoint made on an older version is recognised as such
(``docs/store-format.md``, "Data set versions"). ``LABELS_VERSION`` is the version of the label
generation (``dogma_bench.labels``) a store's labels were made with; it is written into the root
attributes of every store that is built or relabelled.

A version published before v3 can have more than one build: v2 gives one fingerprint per CPU
family, because numpy's vectorised ``sin``/``cos``/``exp`` and libm differ in the last bit between
AVX-512 and AVX2 machines. ``other_builds`` lists those others, so that a store or an entry from any
of them is recognised as that version. From v3 on the data path uses only CPU-independent
arithmetic (``docs/determinism.md``): one fingerprint on every machine, and no ``other_builds``.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["LABELS_VERSION", "DatasetVersion", "VERSIONS", "current_version", "find_version", "version_label"]

# 1: rise-and-fall cells, boxes from the spread of the cell centres (no root attribute)
# 2: extents from the cells' footprint less the DOGMa's blur, boxes placed on the face toward the
#    sensor, L/I-shaped objects sized by their largest consistent span, flicker tracks dropped,
#    moving-ego sequences labelled in a world grid (docs/labels.md)
# 3: pieces of one car joined into one track, large objects' headings from long windows turned onto
#    their faces, track fragments bridged across occlusions (``occluded`` label boxes), moving-ego
#    tracks with a high filter velocity variance dropped (docs/labels.md)
LABELS_VERSION = 3


@dataclass(frozen=True)
class DatasetVersion:
    """One published version of a benchmark data set."""

    name: str  # the recipe's name (datasets/<name>.toml)
    version: int
    fingerprint: str
    labels_version: int
    note: str
    other_builds: tuple[tuple[str, str], ...] = ()  # (fingerprint, the CPUs that build it)

    @property
    def label(self) -> str:
        return f"{self.name} v{self.version}"

    @property
    def fingerprints(self) -> tuple[str, ...]:
        """Every build's fingerprint, the first published one first."""
        return (self.fingerprint, *(f for f, _ in self.other_builds))


VERSIONS: tuple[DatasetVersion, ...] = (
    DatasetVersion("benchmark-small", 1, "1f146c66026255ae59223438ea443a3dc1f56281aeb6ffe18fcfdd2573bbbead", 1,
                   "first release: labels from the spread of the cell centres"),
    DatasetVersion("benchmark-small", 2, "1e8330cd110ca0ee837d033dad0b558fffc1805bfd5c88958e3f00ef3379f88e", 2,
                   "labels without size bias: footprint extents, face placement, fewer false tracks (built on a CPU with "
                   "AVX-512)",
                   other_builds=(("fa00ab05f6afb6ae52563ee9d04b4e50405d03e31c3a9daeb76160a491af3542",
                                  "CPUs with AVX2 and no AVX-512"),)),
    DatasetVersion("benchmark-small", 3, "5d5c50756eb76ddd70de48246c19dce6a4032f4ddcfa7508d74b8c163515490a", 3,
                   "one fingerprint on every CPU (deterministic transcendentals, no BLAS or libm in the data path); "
                   "occluders, groups and crossings behind parked cars (26 % of in-grid truth hidden); labels that "
                   "join car pieces and bridge occlusions"),
)


def find_version(fingerprint: str | None) -> DatasetVersion | None:
    """The published version with this fingerprint, or None (a data set of your own)."""
    return next((v for v in VERSIONS if fingerprint and fingerprint in v.fingerprints), None)


def current_version(name: str) -> DatasetVersion:
    """The newest published version of the data set ``name``; ``KeyError`` if none is published."""
    versions = [v for v in VERSIONS if v.name == name]
    if not versions:
        raise KeyError(f"no published versions of the data set {name!r}")
    return max(versions, key=lambda v: v.version)


def version_label(fingerprint: str | None) -> str:
    """How a data set is named to a reader: ``"benchmark-small v2"``, ``"benchmark-small v1 (older
    version; the current one is v2)"``, or ``"unpublished data set"``."""
    v = find_version(fingerprint)
    if v is None:
        return "unpublished data set"
    newest = current_version(v.name)
    if newest.version == v.version:
        return v.label
    return f"{v.label} (older version; the current one is v{newest.version})"
