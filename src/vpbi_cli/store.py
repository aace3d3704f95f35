"""Results folder: Parquet parts per batch, manifest, atomic writes, resume.

results/<study>/
  manifest.json      tool version, case SHA-256, resolved case, grid, timings, batches done
  case.toml          the resolved case (tomli-w), re-runnable as it is
  summary.parquet    one row per scenario (written when the run completes)
  histories.parquet  long format (when output.histories)
  parts/summary/part-NNNNNN.parquet, parts/histories/part-NNNNNN.parquet
                     one Parquet dataset per table while a run is in progress, each batch
                     written by whichever process solved it (removed at the end)

Every file is written to a temporary name in the same folder and renamed into place, so a
reader never sees half a file and an interrupted run leaves only whole parts behind.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

from .case import CaseError

SUMMARY = "summary.parquet"
HISTORIES = "histories.parquet"
MANIFEST = "manifest.json"
CASE_TOML = "case.toml"
PARTS = "parts"


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _tmp_beside(path: Path) -> tuple[int, str]:
    """A temporary file next to ``path`` with the usual permissions (mkstemp makes 0600)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.chmod(tmp, 0o666 & ~_umask())
    return fd, tmp


def atomic_write_bytes(path: Path, data: bytes) -> None:
    path = Path(path)
    fd, tmp = _tmp_beside(path)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_table(path: Path, table: pa.Table) -> None:
    path = Path(path)
    fd, tmp = _tmp_beside(path)
    os.close(fd)
    try:
        pq.write_table(table, tmp)
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def with_units(table: pa.Table, units: dict) -> pa.Table:
    """Attach {"unit": ...} field metadata (and a schema-level units map)."""
    fields = []
    for f in table.schema:
        u = units.get(f.name)
        fields.append(f.with_metadata({"unit": u}) if u is not None else f)
    meta = {b"vpbi.units": json.dumps({k: v for k, v in units.items()
                                       if k in table.column_names}).encode()}
    return table.cast(pa.schema(fields, metadata=meta))


class ResultStore:
    def __init__(self, root: Path):
        self.root = Path(root)
        self.parts = self.root / PARTS

    # -- lifecycle ---------------------------------------------------------------------
    def exists(self) -> bool:
        return self.root.exists() and any(
            (self.root / n).exists() for n in (MANIFEST, SUMMARY, HISTORIES, PARTS))

    def check(self, overwrite: bool, resume: bool, resolved: dict) -> dict | None:
        """Raise CaseError if the folder cannot be used as asked; writes nothing. Returns
        the manifest to continue from when resuming, else None."""
        if resume and overwrite:
            raise CaseError("--resume and --overwrite cannot be used together")
        if not self.exists():
            return None
        if resume:
            man = self.read_manifest()
            if man is None:
                raise CaseError(f"{self.root}: cannot resume: no {MANIFEST} found")
            if man.get("resolved_case") != json.loads(json.dumps(resolved, default=str)):
                raise CaseError(f"{self.root}: cannot resume: the results were made from "
                                f"a different case (hash {man.get('case_sha256', '?')[:12]}"
                                f"); use --overwrite or another --out")
            return man
        if not overwrite:
            raise CaseError(f"{self.root}: results already exist; use --resume to finish "
                            f"an interrupted run, --overwrite to replace them, or --out")
        return None

    def prepare(self, overwrite: bool, resume: bool, case_sha: str, resolved: dict) -> dict:
        """Create or reopen the folder; returns the manifest to continue from ({} if new)."""
        man = self.check(overwrite, resume, resolved)
        if man is not None:
            return man
        if self.exists():
            self._clear()  # check() allowed it: --overwrite
        self.root.mkdir(parents=True, exist_ok=True)
        self.parts.mkdir(exist_ok=True)
        return {}

    def _clear(self):
        for name in (SUMMARY, HISTORIES, MANIFEST, CASE_TOML):
            p = self.root / name
            if p.exists():
                p.unlink()
        if self.parts.exists():
            shutil.rmtree(self.parts)
        report = self.root / "report"
        if report.exists():
            shutil.rmtree(report)

    def read_manifest(self) -> dict | None:
        p = self.root / MANIFEST
        if not p.exists():
            return None
        return json.loads(p.read_text())

    def write_manifest(self, manifest: dict) -> None:
        atomic_write_bytes(self.root / MANIFEST,
                           json.dumps(manifest, indent=2, default=str).encode())

    def write_case_toml(self, text: str) -> None:
        atomic_write_bytes(self.root / CASE_TOML, text.encode())

    # -- parts -------------------------------------------------------------------------
    def part_path(self, kind: str, batch: int) -> Path:
        return self.parts / kind / f"part-{batch:06d}.parquet"

    def write_part(self, kind: str, batch: int, table: pa.Table) -> None:
        """Atomic: a batch solved twice (a worker lost and its task rerun) replaces its part
        with identical rows, so no row is ever duplicated."""
        path = self.part_path(kind, batch)
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_table(path, table)

    def batches_on_disk(self) -> set[int]:
        """Batches whose summary part exists (the summary is written last: complete)."""
        folder = self.parts / "summary"
        if not folder.exists():
            return set()
        return {int(f.stem.split("-")[1]) for f in folder.glob("part-*.parquet")}

    def finalize(self, batches: list[int], units: dict, histories: bool) -> dict:
        """Merge the parts into summary.parquet / histories.parquet (streamed), then drop
        the parts. Returns row counts."""
        counts = {}
        for kind, name, wanted in (("summary", SUMMARY, True), ("histories", HISTORIES,
                                                                 histories)):
            files = [self.part_path(kind, b) for b in sorted(batches)]
            files = [f for f in files if f.exists()]
            if not wanted or not files:
                continue
            counts[kind] = self._merge(files, self.root / name, units)
        if self.parts.exists():
            shutil.rmtree(self.parts)
        return counts

    def _merge(self, files, target: Path, units: dict) -> int:
        fd, tmp = _tmp_beside(target)
        os.close(fd)
        rows = 0
        try:
            # union of the parts' columns (a batch whose scenarios all failed may lack some)
            fields = {}
            for f in files:
                for fld in pq.read_schema(f):
                    if fld.name not in fields or pa.types.is_null(fields[fld.name].type):
                        fields[fld.name] = fld
            schema = pa.schema(list(fields.values()),
                               metadata=pq.read_schema(files[0]).metadata)
            writer = pq.ParquetWriter(tmp, schema)
            for f in files:
                t = pq.read_table(f)
                for fld in schema:
                    if fld.name not in t.column_names:
                        t = t.append_column(fld, pa.nulls(t.num_rows, fld.type))
                t = t.select(schema.names).cast(schema)
                writer.write_table(t)
                rows += t.num_rows
            if writer is not None:
                writer.close()
            os.replace(tmp, target)
        except BaseException:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise
        return rows
