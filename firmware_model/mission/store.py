"""The vehicle's stored plans (``--mission-file``), kept across restarts as ArduPilot keeps its mission, fence and
rally points in its eeprom.

The file is JSON::

    {"format": "hexlink-plans", "version": 1,
     "plans": {"mission": [ITEM, ...], "fence": [...], "rally": [...]},
     "sha256": "<hex SHA-256 of the plans, as compact JSON with sorted keys>"}

each ITEM an object with ``RawItem``'s fields but ``mission_type`` (the list it is in says it): the items exactly
as uploaded (MISSION's first is the uploaded home item). It is written whole, atomically (a temporary file, fsync,
rename), and on loading refused whole, with the reason, if it does not parse, has another format or version, its
checksum does not match (a file edited or cut short), or any item or plan breaks the checks an upload passes.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

from firmware_model.mission.checks import check_plan
from firmware_model.mission.items import MAX_ITEMS, TYPE_NAMES, RawItem, check_item
from hexlink.link.logs import write_atomically

FORMAT, VERSION = "hexlink-plans", 1
FIELDS = RawItem._fields[:-1]                      # all but mission_type
INT_FIELDS = {"seq": (0, 65535), "frame": (0, 255), "command": (0, 65535), "current": (0, 255),
              "autocontinue": (0, 255), "x": (-(1 << 31), (1 << 31) - 1), "y": (-(1 << 31), (1 << 31) - 1)}
Plans = dict[int, tuple[RawItem, ...]]


class PlanFileError(ValueError):
    """A stored-plans file that cannot be used, and why."""


def checksum(plans: dict) -> str:
    """The file's sha256: of the plans as compact JSON with sorted keys."""
    return hashlib.sha256(json.dumps(plans, sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def save_plans(path: str | Path, plans: Plans) -> None:
    """Write every plan to ``path`` atomically: a reader sees the old file or the new one, never half of one."""
    body = {TYPE_NAMES[t]: [dict(zip(FIELDS, item[:-1], strict=True)) for item in plans.get(t, ())]
            for t in TYPE_NAMES}
    doc = {"format": FORMAT, "version": VERSION, "plans": body, "sha256": checksum(body)}
    write_atomically(path, json.dumps(doc, indent=1) + "\n")


def load_plans(path: str | Path) -> Plans:
    """The plans of ``path``, every one checked; PlanFileError (with the reason) if any part is wrong. A missing
    file is no plans."""
    path = Path(path)
    if not path.exists():
        return {}
    try:
        doc = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PlanFileError(f"{path}: not a plans file ({exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise PlanFileError(f"{path}: not a {FORMAT} version {VERSION} file")
    body = doc.get("plans")
    if not isinstance(body, dict) or set(body) - set(TYPE_NAMES.values()):
        raise PlanFileError(f"{path}: 'plans' must hold only {', '.join(TYPE_NAMES.values())}")
    if doc.get("sha256") != checksum(body):
        raise PlanFileError(f"{path}: checksum mismatch (edited or damaged)")
    plans: Plans = {}
    for mission_type, name in TYPE_NAMES.items():
        rows = body.get(name, [])
        if not isinstance(rows, list) or len(rows) > MAX_ITEMS[mission_type]:
            raise PlanFileError(f"{path}: {name}: not a list of at most {MAX_ITEMS[mission_type]} items")
        items = tuple(_item(path, name, i, row, mission_type) for i, row in enumerate(rows))
        refusal = check_plan(mission_type, items)
        if refusal is not None:
            raise PlanFileError(f"{path}: {name}: {refusal[1]}")
        plans[mission_type] = items
    return plans


def _item(path: Path, name: str, index: int, row, mission_type: int) -> RawItem:
    where = f"{path}: {name} item {index}"
    if not isinstance(row, dict) or set(row) != set(FIELDS):
        raise PlanFileError(f"{where}: must have exactly the fields {', '.join(FIELDS)}")
    for field, (lo, hi) in INT_FIELDS.items():
        v = row[field]
        if not isinstance(v, int) or isinstance(v, bool) or not lo <= v <= hi:
            raise PlanFileError(f"{where}: {field} must be a whole number {lo}..{hi}")
    for field in ("param1", "param2", "param3", "param4", "z"):
        v = row[field]
        if not isinstance(v, (int, float)) or isinstance(v, bool):
            raise PlanFileError(f"{where}: {field} must be a number")
    if row["seq"] != index:
        raise PlanFileError(f"{where}: seq {row['seq']} out of order")
    item = RawItem(*(row[f] if f in INT_FIELDS else float(row[f]) for f in FIELDS), mission_type)
    refusal = check_item(item)
    if refusal is not None:
        raise PlanFileError(f"{where}: {refusal[1]}")
    return item
