"""A leaderboard: user results (one CSV file) beside the paper's published rows, ranked per benchmark.

Ranking rule. A *board* is one (dataset name, protocol name@version, condition group) triple; rows are ranked only
within one board, never across protocols (their numbers are not comparable), datasets or condition groups (a result
scored under a protocol with condition groups, e.g. md4all's day / night / rain, adds one row per group, and ``all``
is the one for every image; other results have only ``all``). Within a board, user rows are
ranked among the user rows scored on the same dataset content (``manifest_hash``); published rows of the same
dataset name and protocol are listed beside them as unranked references, marked ``source=published`` and with the
real benchmark they were measured on (a synthetic ``rc-night`` shares the name, not the data).

The board file (CSV, ``$NIGHTBENCH_BOARD`` or ``./leaderboard.csv``) stores user rows only; published rows come from
the package data (:mod:`nightbench.leaderboard.published`).
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import pandas as pd

from nightbench import __version__
from nightbench.errors import NightbenchError
from nightbench.io.atomic import write_text
from nightbench.io.hashing import sha256_bytes, sha256_file
from nightbench.leaderboard.published import DATASET_KINDS, REAL_BENCHMARKS, published_rows
from nightbench.metrics.core import HIGHER_IS_BETTER, METRIC_NAMES, PAPER_METRICS
from nightbench.metrics.results import Results, read_results
from nightbench.protocols import protocol_from_definition

BOARD_ENV = "NIGHTBENCH_BOARD"
DEFAULT_BOARD = "leaderboard.csv"
ALL_GROUP = "all"
COLUMNS = ["dataset", "dataset_kind", "manifest_hash", "protocol", "group", "protocol_sha256", "method", "source",
           *METRIC_NAMES, "ci95", "images", "split", "nightbench_version", "results_path", "results_sha256",
           "predictions_sha256", "protocol_definition", "citation", "table", "note"]
PUBLISHED_CHOICES = ("all", "main", "none")  # main = the paper's Table 1 only


def default_board_path() -> Path:
    """``$NIGHTBENCH_BOARD`` when set, else ``./leaderboard.csv``."""
    return Path(os.environ.get(BOARD_ENV) or DEFAULT_BOARD)


def scoring_rules(definition: dict) -> dict:
    """The rules of an embedded protocol definition that decide the numbers (:meth:`Protocol.scoring_rules`; fields
    an older nightbench did not write take their defaults). A definition that is no complete protocol (a hand-made
    file) is taken as it is."""
    try:
        return protocol_from_definition(definition).scoring_rules()
    except NightbenchError:
        return definition


def protocol_sha256(definition: dict) -> str:
    """Hash of a protocol's scoring rules (canonical JSON): two results share a protocol only if these match; edited
    descriptions or notes do not make another protocol."""
    normal = scoring_rules(definition)
    return sha256_bytes(json.dumps(normal, sort_keys=True, separators=(",", ":")).encode())


# --- the board file ------------------------------------------------------------------------------
def load_board(path: str | Path) -> pd.DataFrame:
    """User rows of a board file (empty when the file does not exist yet)."""
    path = Path(path)
    if not path.exists():
        return pd.DataFrame(columns=COLUMNS)
    try:
        df = pd.read_csv(path, dtype=str, keep_default_na=False)
    except (pd.errors.ParserError, pd.errors.EmptyDataError, UnicodeDecodeError) as exc:
        raise NightbenchError(f"cannot read leaderboard ({exc})", path) from None
    missing = [c for c in ("dataset", "protocol", "method", "abs_rel") if c not in df.columns]
    if missing:
        raise NightbenchError(f"not a nightbench leaderboard (no column {', '.join(missing)})", path)
    for c in COLUMNS:
        if c not in df.columns:
            df[c] = ""
    df.loc[df["group"] == "", "group"] = ALL_GROUP  # boards written before condition groups
    for m in METRIC_NAMES:
        df[m] = df[m].map(lambda t, m=m: _float(t, m, path)).astype(float)  # Python's float(): exact round trip
    return df[COLUMNS]


def _float(text: str, metric: str, path: Path) -> float:
    if text in ("", "nan", "NaN"):
        return float("nan")
    try:
        return float(text)
    except ValueError:
        raise NightbenchError(f"column {metric} holds a non-number ({text!r})", path) from None


def save_board(df: pd.DataFrame, path: str | Path) -> None:
    """Write the user rows atomically (temp file then rename), columns in the documented order."""
    write_text(path, df[COLUMNS].to_csv(index=False, lineterminator="\n"))  # full float precision


def rows_from_results(results_path: str | Path, method: str) -> list[dict]:
    """Board rows from a ``results.json``: dataset identity, protocol, metrics, CIs, hashes, source=user; one row for
    all images (group ``all``), then one per condition group of the protocol that holds images."""
    if not method or not method.strip():
        raise NightbenchError("--method must name the method (non-empty)")
    res = read_results(results_path)
    ds, proto = res.dataset, res.protocol_definition
    row = {c: "" for c in COLUMNS}
    row.update({
        "dataset": ds["name"], "dataset_kind": ds.get("kind", ""), "manifest_hash": ds["manifest_hash"],
        "protocol": res.protocol_id, "group": ALL_GROUP, "protocol_sha256": protocol_sha256(proto),
        "method": method.strip(), "source": "user",
        "ci95": json.dumps(res.ci95, sort_keys=True, separators=(",", ":")),
        "images": str(res.counts.get("images", "")), "split": res.split,
        "nightbench_version": str(res.data.get("nightbench_version") or __version__),
        "results_path": str(res.path.resolve()), "results_sha256": sha256_file(res.path),
        "predictions_sha256": str(res.predictions.get("sha256", "")),
        "protocol_definition": json.dumps(proto, sort_keys=True, separators=(",", ":")),
    })
    rows = [{**row, **_metric_cells(res.metrics)}]
    for name, g in _groups(res).items():
        rows.append({**row, **_metric_cells(g), "group": name, "images": str(g["images"]), "ci95": "{}"})
    return rows


def _groups(res: Results) -> dict[str, dict]:
    """The condition groups of a result that hold images, without ``all`` (the result's own row)."""
    return {k: g for k, g in res.groups.items() if k != ALL_GROUP and g.get("images")}


def _metric_cells(values: dict) -> dict[str, float]:
    return {m: float("nan") if values.get(m) is None else float(values[m]) for m in METRIC_NAMES}


def add_result(results_path: str | Path, method: str, board_path: str | Path | None = None,
               replace: bool = False) -> dict:
    """Append a result to the board file. Refuses a duplicate (same results file, or same method on the same
    board and data) unless ``replace``, and a protocol name whose definition differs from rows already there."""
    board_path = Path(board_path) if board_path is not None else default_board_path()
    rows = rows_from_results(results_path, method)
    row = rows[0]
    df = load_board(board_path)
    same_proto = df[df["protocol"] == row["protocol"]]
    known = same_proto["protocol_sha256"]
    known = pd.Series([protocol_sha256(json.loads(t)) if t else k for t, k in
                       zip(same_proto["protocol_definition"], known)], index=same_proto.index, dtype=str)
    clash = same_proto[(known != "") & (known != row["protocol_sha256"])]
    if len(clash):
        raise NightbenchError(
            f"protocol '{row['protocol']}' on this board has a different definition than in "
            f"{row['results_path']} (rows: {', '.join(clash['method'])}); "
            "give a modified protocol a new name or version",
            board_path)
    dup_file = df[df["results_sha256"] == row["results_sha256"]]
    same_slot = (df["dataset"] == row["dataset"]) & (df["protocol"] == row["protocol"]) & \
                (df["manifest_hash"] == row["manifest_hash"]) & (df["method"] == row["method"])
    if not replace and len(dup_file):
        raise NightbenchError(f"this results file is already on the board as '{dup_file['method'].iloc[0]}' "
                              "(use --replace to overwrite)", board_path)
    if not replace and same_slot.any():
        raise NightbenchError(f"method '{row['method']}' already has a row for {row['dataset']} / {row['protocol']} "
                              "(use --replace to overwrite, or another --method name)", board_path)
    if replace:
        df = df[~(same_slot | (df["results_sha256"] == row["results_sha256"]))]
    df = pd.concat([df, pd.DataFrame(rows, columns=COLUMNS)], ignore_index=True) if len(df) else \
        pd.DataFrame(rows, columns=COLUMNS)
    save_board(df, board_path)
    return row


# --- selection and ranking -----------------------------------------------------------------------
def all_rows(board_path: str | Path | None = None, published: str = "all") -> pd.DataFrame:
    """User rows of the board file plus the published rows (``all`` tables, ``main`` = Table 1, or ``none``);
    published rows repeated verbatim across paper tables appear once (see :func:`_merge_repeats`)."""
    if published not in PUBLISHED_CHOICES:
        raise NightbenchError(f"--published must be one of {', '.join(PUBLISHED_CHOICES)}, not '{published}'")
    user = load_board(board_path if board_path is not None else default_board_path())
    frames = [user]
    if published != "none":
        pub = _merge_repeats(published_rows(["Table 1"] if published == "main" else None))
        pub = pub.assign(manifest_hash="", group=ALL_GROUP, dataset_kind=pub["dataset"].map(
            DATASET_KINDS).fillna(""))
        frames.append(pub.reindex(columns=COLUMNS + ["label", "table_label", "digits"]))
    frames = [f for f in frames if len(f)]
    if not frames:
        return pd.DataFrame(columns=COLUMNS)
    return pd.concat(frames, ignore_index=True)


def _merge_repeats(pub: pd.DataFrame) -> pd.DataFrame:
    """One row per published (dataset, protocol, method, numbers): a row the paper repeats verbatim in another
    table (e.g. Table 1's nuScenes rows in the supplementary) is shown once, naming every table it appears in."""
    key = ["dataset", "protocol", "method", *PAPER_METRICS]
    merged = pub.groupby(key, sort=False, dropna=False).agg(
        {c: "first" for c in pub.columns if c not in key and c != "table"} | {"table": " + ".join}).reset_index()
    return merged[pub.columns]


def _matches(values: pd.Series, wanted: str) -> pd.Series:
    """Exact match, or an unversioned protocol name matching every version (``rnw-robotcar`` ~ ``rnw-robotcar@1``)."""
    return (values == wanted) | (values.str.split("@").str[0] == wanted)


def select(df: pd.DataFrame, dataset: list[str] | str | None = None,
           protocol: list[str] | str | None = None) -> pd.DataFrame:
    """Rows of the named dataset(s) and protocol(s); None keeps all."""
    out = df
    for col, wanted in (("dataset", dataset), ("protocol", protocol)):
        if wanted is None or wanted == [] or wanted == ():
            continue
        wanted = [wanted] if isinstance(wanted, str) else list(wanted)
        mask = pd.Series(False, index=out.index)
        for w in wanted:
            mask |= _matches(out[col].astype(str), w)
        out = out[mask]
    return out


def cross_protocol_reason(df: pd.DataFrame) -> str:
    """Why rows under different protocols cannot share one ranking: the definition fields that differ."""
    protocols = sorted(df["protocol"].unique())
    defs: dict[str, dict] = {}
    declared: dict[str, list] = {}
    for name in protocols:
        texts = [t for t in df.loc[df["protocol"] == name, "protocol_definition"].fillna("") if t]
        if texts:
            defs[name] = scoring_rules(json.loads(texts[0]))
            declared[name] = json.loads(texts[0]).get("not_comparable_with") or []
    reason = (f"rows are ranked only within one protocol, and the selection holds {len(protocols)}: "
              f"{', '.join(protocols)}")
    if len(defs) >= 2:
        a, b = list(defs)[:2]
        keys = [k for k in defs[a] if k not in ("name", "base_name") and defs[a].get(k) != defs[b].get(k)]
        if keys:
            diffs = "; ".join(f"{k}: {_short(defs[a].get(k))} vs {_short(defs[b].get(k))}" for k in keys[:4])
            reason += f" ({a} and {b} differ in {diffs})"
        if b in declared[a]:
            reason += f"; {a} declares itself not comparable with {b}"
    return reason + ". Their numbers are not comparable; select one --protocol (or omit it to list each board apart)"


def _short(v) -> str:
    text = json.dumps(v, sort_keys=True) if not isinstance(v, str) else v
    return text if len(text) <= 40 else text[:37] + "..."


def rank(df: pd.DataFrame, by: str = "abs_rel") -> pd.DataFrame:
    """Add ``rank`` (1 = best by ``by``) to user rows within each (dataset, protocol, group, manifest_hash);
    published rows get no rank. Rows come back sorted by board, then by the metric."""
    if by not in METRIC_NAMES:
        raise NightbenchError(f"cannot rank by '{by}': choose one of {', '.join(METRIC_NAMES)}")
    out = df.copy()
    asc = by not in HIGHER_IS_BETTER
    out["rank"] = pd.array([pd.NA] * len(out), dtype="Int64")
    user = out["source"] == "user"
    if user.any():
        ranks = out[user].groupby(["dataset", "protocol", "group", "manifest_hash"])[by].rank(
            method="min", ascending=asc, na_option="bottom")
        out.loc[user, "rank"] = ranks.astype("Int64")
    out["_key"] = out[by] if asc else -out[by]
    out = out.sort_values(["dataset", "protocol", "group", "_key", "source"], kind="stable", na_position="last")
    return out.drop(columns="_key").reset_index(drop=True)


def boards(df: pd.DataFrame, by: str = "abs_rel", single: bool = False
           ) -> list[tuple[tuple[str, str, str], pd.DataFrame]]:
    """Split rows into boards ((dataset, protocol, group) -> ranked rows; ``all`` first, then the protocol's other
    condition groups). With ``single`` (the caller asked for one ranking) a selection spanning several protocols or
    datasets is refused with the reason."""
    if single and df["dataset"].nunique() > 1:
        raise NightbenchError(f"rows are ranked only within one dataset, and the selection holds "
                              f"{', '.join(sorted(df['dataset'].unique()))}; select one --dataset")
    if single and df["protocol"].nunique() > 1:
        raise NightbenchError(cross_protocol_reason(df))
    ranked = rank(df, by)
    out = [(key, g.reset_index(drop=True)) for key, g in ranked.groupby(["dataset", "protocol", "group"], sort=True)]
    return sorted(out, key=lambda kg: (kg[0][0], kg[0][1], kg[0][2] != ALL_GROUP))  # stable: groups keep name order


def data_label(row: pd.Series) -> str:
    """Which data a row was measured on: the real benchmark for published rows, the content hash for user rows."""
    if row["source"] == "published":
        return REAL_BENCHMARKS.get(row["dataset"], "real data (paper)")
    return f"sha256:{str(row['manifest_hash'])[:12]}"
