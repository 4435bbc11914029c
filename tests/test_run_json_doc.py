"""docs/run-json.md matches the JSON that ``pathcorr run --json`` writes, both ways: every key
the JSON holds is documented in its section's table, and every documented key is emitted."""

import re
from pathlib import Path

import pytest

from pathcorr.simulation.job_report import run_json

DOC = (Path(__file__).resolve().parents[1] / "docs" / "run-json.md").read_text(encoding="utf-8")
SECTION = re.compile(r"^#+ `?([\w.<>\[\]]+)`?\s*$|^## Top level$")


def documented() -> dict[str, set[str]]:
    """Section name (``top``, ``points[]``, ``robots.<program>.rows[]`` ...) -> keys in its table."""
    out: dict[str, set[str]] = {}
    section = None
    for line in DOC.splitlines():
        if line.startswith("#"):
            m = SECTION.match(line)
            section = "top" if line == "## Top level" else (m.group(1) if m else None)
            continue
        if section and line.startswith("| `"):
            first = line.split("|")[1]
            # `per_kind.<kind>`: the key is per_kind, its entries are named by the kind
            keys = re.findall(r"`([\w.<>]+)`", first)
            out.setdefault(section, set()).update(k.split(".<")[0] for k in keys)
    return out


@pytest.fixture(scope="module")
def emitted(default_job) -> dict[str, set[str]]:
    d = run_json(default_job)
    robots = list(d["robots"].values())
    rows = [r for p in robots for r in p["rows"]]
    est = d["estimate"]
    return {
        "top": set(d),
        "points[]": set().union(*(p.keys() for p in d["points"])),
        "estimate": set(est),
        "estimate.consistency": set(est["consistency"] or {}),
        "robots.<program>": set().union(*(p.keys() for p in robots)),
        "robots.<program>.attention": set().union(*(p["attention"].keys() for p in robots)),
        "robots.<program>.rows[]": set().union(*(r.keys() for r in rows)),
    }


def test_every_emitted_key_is_documented(emitted):
    doc = documented()
    missing = {s: sorted(keys - doc.get(s, set())) for s, keys in emitted.items() if keys - doc.get(s, set())}
    assert not missing, f"keys the JSON holds that docs/run-json.md does not document: {missing}"


def test_every_documented_key_is_emitted(emitted):
    doc = documented()
    stale = {s: sorted(doc[s] - keys) for s, keys in emitted.items() if doc.get(s, set()) - keys}
    assert not stale, f"keys docs/run-json.md documents that the JSON does not hold: {stale}"
    assert set(emitted) <= set(doc), f"sections without a key table: {sorted(set(emitted) - set(doc))}"
