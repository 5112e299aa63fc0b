"""Reading an offline W&B run back: the records of its ``run-*.wandb`` file.

The file is W&B's datastore: a 7-byte header (``:W&B``, magic ``0xBEE1``, version 0) and then
LevelDB-log framing (32 KiB blocks; records of a 7-byte header: CRC-32C, length, type FULL /
FIRST / MIDDLE / LAST) around serialised ``wandb_internal_pb2.Record`` messages. The wandb
package has no reader of its own in this version, so the test reads the frames here.
"""

from __future__ import annotations

import json
import struct
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from wandb.proto import wandb_internal_pb2 as pb

HEADER = b":W&B" + struct.pack("<HB", 0xBEE1, 0)
BLOCK = 32 * 1024
FULL, FIRST, MIDDLE, LAST = 1, 2, 3, 4


def records(path: Path) -> list[pb.Record]:
    """Every record of a ``.wandb`` file, in order."""
    data = path.read_bytes()
    assert data[:len(HEADER)] == HEADER, f"{path} is not a W&B datastore file"
    out, pending, pos = [], b"", len(HEADER)
    while pos + 7 <= len(data):
        if BLOCK - pos % BLOCK < 7:                 # a block's tail too short for a header
            pos += BLOCK - pos % BLOCK
            continue
        _, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        chunk = data[pos + 7:pos + 7 + length]
        pos += 7 + length
        if kind == FULL:
            pending = chunk
        elif kind == FIRST:
            pending = chunk
            continue
        elif kind == MIDDLE:
            pending += chunk
            continue
        elif kind == LAST:
            pending += chunk
        else:
            break                                   # zero padding at the end
        rec = pb.Record()
        rec.ParseFromString(pending)
        out.append(rec)
    return out


@dataclass
class OfflineRun:
    """What an offline run's directory holds, decoded."""

    directory: Path
    run: pb.RunRecord
    history: list[dict[str, Any]] = field(default_factory=list)
    """one dict per logged row (JSON-decoded values)"""
    step_metrics: dict[str, str] = field(default_factory=dict)
    """metric name -> the metric it is plotted against (``define_metric(step_metric=...)``)"""
    config: dict[str, Any] = field(default_factory=dict)

    def column(self, key: str) -> list[Any]:
        return [row[key] for row in self.history if key in row]

    def table(self, key: str) -> dict[str, Any]:
        """The last table logged under ``key``: ``{"columns": [...], "data": [[...], ...]}``."""
        ref = self.column(key)[-1]
        assert ref["_type"] == "table-file", ref
        return json.loads((self.directory / "files" / ref["path"]).read_text())


def _nest(items: Any) -> dict[str, Any]:
    """History or config items as a dict; a media value's fields (``nested_key``) as a dict."""
    out: dict[str, Any] = {}
    for item in items:
        path = [item.key] if item.key else list(item.nested_key)
        node = out
        for part in path[:-1]:
            node = node.setdefault(part, {})
        node[path[-1]] = json.loads(item.value_json)
    return out


def read_offline_run(root: Path) -> OfflineRun:
    """The one offline run under ``root`` (any depth)."""
    found = sorted(root.rglob("offline-run-*/run-*.wandb"))
    assert len(found) == 1, f"expected one offline W&B run under {root}, found {found}"
    path = found[0]
    recs = records(path)
    runs = [r.run for r in recs if r.WhichOneof("record_type") == "run"]
    assert runs, f"{path} holds no run record"
    assert recs[-1].WhichOneof("record_type") == "exit", f"{path} is incomplete (no exit record)"
    out = OfflineRun(path.parent, runs[0])
    for r in recs:
        kind = r.WhichOneof("record_type")
        if kind == "history":
            out.history.append(_nest(r.history.item))
        elif kind == "metric" and r.metric.step_metric:
            out.step_metrics[r.metric.name] = r.metric.step_metric
        elif kind == "config":
            out.config.update(_nest(r.config.update))
    return out
