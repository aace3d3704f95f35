"""The manifest of a results folder (manifest.json): what a run wrote and from what.

It is read with the same discipline as a case file: a manifest that is not what vpbi
writes (edited by hand, truncated, of another version's format) is refused with the key
path and what is allowed (CaseError, exit 2), never taken at its word and never a
traceback further on. Keys this version does not know are allowed on reading (a later
vpbi's manifest reads); a run writes the manifest afresh from what it knows.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Dict, List, Literal, Optional

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

from ..study.schema import CaseError, read_user_file

MAX_MANIFEST_BYTES = 512 * 2**20  # about 300 B a batch recorded: 1.7 million batches
SHA256 = r"^[0-9a-f]{64}$"


class _Strict(BaseModel):
    # strict: a number written as a string, or a string where a table belongs, is refused
    model_config = ConfigDict(strict=True, extra="allow")


class FileRecord(_Strict):
    """A file vpbi wrote, as written: its SHA-256, rows and size [bytes]."""

    sha256: str = Field(pattern=SHA256)
    rows: int = Field(ge=0)
    bytes: int = Field(ge=0)


class PartRecord(_Strict):
    """One batch's parts: the run that wrote them and each part's record."""

    run: str = Field(min_length=1)
    summary: FileRecord
    histories: Optional[FileRecord] = None
    vehicles: Optional[FileRecord] = None  # a [stream]'s drawn vehicles


class GridRecord(_Strict):
    axes: Dict[str, Any]
    sample: Optional[Dict[str, Any]] = None  # a sampling design (study/sample.Design)
    combine: str
    points: int = Field(ge=0)
    realizations: int = Field(ge=0)
    realizations_label: Any = None
    scenarios: int = Field(ge=0)


class Manifest(_Strict):
    tool: Literal["vpbi"]
    version: str
    case_file: str
    case_sha256: str
    data_files: Dict[str, str] = {}
    resolved_case: Dict[str, Any]
    auto_resolved: Dict[str, Any] = {}
    grid: GridRecord
    batch_size: int = Field(ge=1)
    batches_total: int = Field(ge=0)
    batches_done: List[int] = []
    executor: str = "local"
    started: str = ""
    timings: Dict[str, Any] = {}
    status: Literal["running", "complete"]
    run_id: Optional[str] = None  # the run that wrote this manifest last
    runs: List[str] = []  # every run that has written parts into this folder
    parts: Dict[str, PartRecord] = {}  # batch (as text) -> its parts
    tables: Dict[str, FileRecord] = {}  # summary.parquet, histories.parquet, vehicles.parquet
    rows: Dict[str, int] = {}
    failed: Optional[int] = None
    finished: Optional[str] = None

    @model_validator(mode="after")
    def _consistent(self):
        n = self.grid.scenarios
        if self.batches_total != math.ceil(n / self.batch_size):
            raise ValueError(f"batches_total {self.batches_total} does not match "
                             f"grid.scenarios {n} in batches of {self.batch_size} "
                             f"({math.ceil(n / self.batch_size)})")
        bad = [b for b in self.batches_done if not 0 <= b < self.batches_total]
        if bad or len(set(self.batches_done)) != len(self.batches_done):
            raise ValueError(f"batches_done: {bad[:5] or 'repeated batches'}; allowed: "
                             f"each batch 0 to {self.batches_total - 1} once")
        for key in self.parts:
            if not key.isdigit() or not 0 <= int(key) < self.batches_total:
                raise ValueError(f"parts: batch {key!r}; allowed: 0 to "
                                 f"{self.batches_total - 1}")
        if self.status == "complete" and self.run_id is not None and "summary.parquet" \
                not in self.tables:
            raise ValueError("status is complete but tables lists no summary.parquet")
        return self


def parse_manifest(path: Path, data: bytes) -> Manifest:
    """The manifest of ``data`` (the bytes of ``path``), or CaseError naming the key."""
    try:
        raw = json.loads(data.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise CaseError(f"{path}: not a readable vpbi manifest (truncated or edited?): "
                        f"{exc}") from None
    if not isinstance(raw, dict):
        raise CaseError(f"{path}: not a vpbi manifest (a JSON object is expected)")
    try:
        return Manifest.model_validate(raw)
    except ValidationError as err:
        raise CaseError("\n".join(_messages(path, err))) from None
    except RecursionError:
        raise CaseError(f"{path}: nested too deeply") from None


MAX_MESSAGES = 20


def _messages(path: Path, err: ValidationError) -> list[str]:
    errors = err.errors()
    lines = []
    for e in errors[:MAX_MESSAGES]:
        key = ".".join(str(x) for x in e["loc"]) or "(top level)"
        given = repr(e.get("input"))[:60] if "input" in e else ""
        lines.append(f"{path}: {key}: {e['msg']}" + (f" (found {given})" if given else "")
                     + "; this manifest is not as vpbi wrote it: use --overwrite to start "
                       "again, or restore the file")
    if len(errors) > MAX_MESSAGES:
        lines.append(f"{path}: ... and {len(errors) - MAX_MESSAGES} more problems")
    return lines


def read_manifest(path: Path) -> Manifest:
    return parse_manifest(path, read_user_file(path, "manifest", MAX_MANIFEST_BYTES))


def is_vpbi_manifest(path: Path) -> bool:
    """Whether ``path`` reads as JSON naming vpbi as its tool (the folder is vpbi's), valid
    or not."""
    try:
        raw = json.loads(read_user_file(path, "manifest", MAX_MANIFEST_BYTES))
    except (OSError, ValueError, CaseError, RecursionError):
        return False
    return isinstance(raw, dict) and raw.get("tool") == "vpbi"
