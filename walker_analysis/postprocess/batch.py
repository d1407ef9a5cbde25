"""A batch of trials: each processed and saved on its own; a bad trial is reported and skipped."""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from walker_daq.bags.labels import slug
from walker_daq.bags.reader import BagError

from .process import TrialResult, process_trial
from .sections import SectionCriteria
from .selection import TrialSelection, save_selection
from .settling import SettlingRule
from .tables import trial_summary, write_csv, write_trial_tables
from .trial import TrialError


@dataclass
class BatchResult:
    results: list[TrialResult] = field(default_factory=list)  # trials with usable data
    failures: list[tuple[str, str]] = field(default_factory=list)  # (trial or bag, message)
    damaged: list[tuple[str, str]] = field(default_factory=list)  # (trial, message): processed without the
    # messages of its bag's damaged spans (file, bytes, topics, time span, count in the message)
    outputs: dict[str, Path] = field(default_factory=dict)  # trial -> its output directory


def safe_name(name: str) -> str:
    """A directory name for a trial label ("L#4" -> "L4"; at most 100 characters and a hash)."""
    return slug(name)


def damage_message(trial: str, damage: Sequence[str], processed: bool) -> str:
    """The DAMAGED note of a trial: every lost span of its bag (file, bytes or rows, topics, time span, count)."""
    how = "processed without what was lost" if processed else "not processed"
    return f"trial {trial}: its bag is damaged, {how}: " + "; ".join(damage)


def process_batch(
    bags: Sequence[Path | str],
    out: Path,
    selections: Mapping[str, TrialSelection] | None = None,
    *,
    criteria: SectionCriteria | None = None,
    rule: SettlingRule | None = None,
    progress: Callable[[str], None] | None = None,
    figures: bool = True,
    stop: Callable[[], bool] | None = None,
) -> BatchResult:
    """Process every bag into ``out/<trial>/`` (tables, selection figure); ``out/trials.csv`` summarises them
    and ``out/selection.yaml`` holds the selection used (edit it and pass it back with ``--selection``).
    ``stop()`` true before a trial (Ctrl-C): the rest are skipped as "interrupted", the tables written for
    the trials done."""
    from .figures import selection_figure

    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    selections = dict(selections or {})
    batch = BatchResult()
    used: dict[str, TrialSelection] = {}
    seen: set[str] = set()
    for k, bag in enumerate(bags, start=1):
        bag = Path(bag)
        if stop is not None and stop():
            batch.failures.append((bag.name, f"trial {bag.name}: not processed: interrupted (Ctrl-C)"))
            continue
        if progress:
            progress(f"[{k}/{len(bags)}] {bag}")
        trial = None
        try:
            from .trial import load_trial

            trial = load_trial(bag, progress)
            sel = selections.get(trial.name, selections.get(bag.name))
            result = process_trial(trial, sel, criteria=criteria, rule=rule, progress=progress)
        except TrialError as exc:
            batch.failures.append((exc.trial, str(exc)))
            if progress:
                progress(f"  skipped: {exc}")
            damage = exc.damage or (trial.damage if trial is not None else [])
            if damage:  # the damage may be why: the lost spans, with the trial
                batch.damaged.append((exc.trial, damage_message(exc.trial, damage, processed=False)))
            continue
        except (BagError, OSError) as exc:
            batch.failures.append((bag.name, f"trial {bag.name}: {exc}"))
            if progress:
                progress(f"  skipped: trial {bag.name}: {exc}")
            continue
        except Exception as exc:  # noqa: BLE001 - one bad trial must not cost the batch its tables
            batch.failures.append((bag.name, f"trial {bag.name}: cannot be processed ({type(exc).__name__}: {exc})"))
            if progress:
                progress(f"  skipped: trial {bag.name}: {type(exc).__name__}: {exc}")
            if trial is not None and trial.damage:
                batch.damaged.append((trial.name, damage_message(trial.name, trial.damage, processed=False)))
            continue
        if trial.damage:
            message = damage_message(trial.name, trial.damage, processed=True)
            batch.damaged.append((trial.name, message))
            if progress:
                progress(f"  damaged: {message}")
        name = safe_name(result.name)
        if name in seen:  # two bags of the same trial label
            name = f"{name}_{safe_name(bag.name)}"
        seen.add(name)
        trial_out = out / name
        write_trial_tables(result, trial_out)
        if figures:
            selection_figure(result, trial_out / "selection.png")
        batch.outputs[result.name] = trial_out
        used[result.name] = result.selection
        if result.usable:
            batch.results.append(result)
        else:
            message = f"trial {result.name}: {result.problem()}"
            batch.failures.append((result.name, message))
            if progress:
                progress(f"  skipped: {message}")
    write_csv(out / "trials.csv", [trial_summary(r) for r in batch.results])
    if used:
        save_selection(out / "selection.yaml", used)
    return batch
