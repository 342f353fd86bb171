"""Replaying a recording: :func:`replay` re-simulates the recorded actions from the recorded
seeds and, with ``check``, compares everything with the recording bit for bit;
:class:`RecordedPolicy` plays the recorded actions as a policy on an env with the recorded
settings (see :mod:`consensus_env.recording`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .recording_data import as_recording, settings_differ, split_info

__all__ = ["RecordedPolicy", "replay", "ReplayResult"]


# --- replay as a policy -----------------------------------------------------------------------------
class RecordedPolicy:
    """The recorded actions of a (single-operator) recording as a policy ``obs -> action``.

    A recorded person acted on what they saw; replaying their actions open loop under other
    settings or from another start would not be that person.  So the policy refuses
    (ValueError): an env whose settings differ from the recorded ones (:meth:`check_env`, also
    done when ``env`` is given), seeds not in the recording (:meth:`reset`), and, with
    ``check_observations`` (default), any observation that is not bit for bit the recorded one
    at that step.

    Use: ``policy = RecordedPolicy(DIR, env)``, then per episode ``policy.reset(seed)`` and
    ``env.reset(seed=seed)``; or batched, ``policy.reset([s0, s1, ...])`` with world ``i`` of a
    vector env reset with seed ``s_i``: calls then take ``(B, D)`` observations and return
    ``(B, 2)`` actions.  After a world's recorded episode ends its actions are zeros (the step
    a vector env's autoreset ignores)."""

    def __init__(self, recording, env=None, *, check_observations: bool = True):
        self.recording = as_recording(recording)
        if self.recording.kind != "gymnasium":
            raise ValueError(
                f"RecordedPolicy replays single-operator (gymnasium) recordings, got kind {self.recording.kind!r}"
            )
        self.check_observations = bool(check_observations)
        self._worlds: list | None = None
        if env is not None:
            self.check_env(env)

    @property
    def seeds(self) -> list:
        """The recorded seeds, episode by episode."""
        return self.recording.seeds

    def check_env(self, env) -> None:
        """ValueError unless ``env`` has exactly the recorded settings."""
        diff = settings_differ(self.recording.config, env)
        if diff:
            raise ValueError(
                f"env settings differ from the recording's in {diff}: replaying recorded actions "
                f"under other settings is an open-loop replay, not the recorded operator"
            )

    def reset(self, seeds) -> None:
        """Start the recorded episode(s) of ``seeds`` (an int, or one per world)."""
        batched = not isinstance(seeds, (int, np.integer))
        seeds = list(seeds) if batched else [seeds]
        used: set = set()
        worlds = []
        for s in seeds:
            match = [e for e, ep in enumerate(self.recording.episodes) if ep.seed == s and e not in used]
            if not match:
                raise ValueError(
                    f"seed={s!r} is not a recorded seed (recorded: {self.seeds}): the recorded "
                    f"actions would be replayed open loop from another start"
                )
            used.add(match[0])
            worlds.append([match[0], 0])
        self._worlds = worlds
        self._batched = batched

    def __call__(self, obs):
        if self._worlds is None:
            raise RuntimeError("call reset(seed) (or reset([seeds])) before the first action")
        obs = np.asarray(obs)
        batch = obs.reshape(len(self._worlds), -1) if self._batched else obs.reshape(1, -1)
        if batch.shape[0] != len(self._worlds):
            raise ValueError(f"got {batch.shape[0]} observations for {len(self._worlds)} worlds")
        out = np.zeros((len(self._worlds), 2), dtype=np.float32)
        for w, (e, t) in enumerate(self._worlds):
            ep = self.recording.episodes[e]
            if t >= ep.steps:
                continue
            rec = ep.observations[t]
            if self.check_observations and not _same_bits(batch[w].astype(rec.dtype, copy=False), rec):
                raise ValueError(
                    f"observation at step {t} of episode {e} (seed {ep.seed}) differs from the recording: "
                    f"the env is not the recorded one (settings, seed or package versions), so its "
                    f"actions would be an open-loop replay"
                )
            out[w] = ep.actions[t]
            self._worlds[w][1] = t + 1
        return out if self._batched else out[0]


# --- replay and check ---------------------------------------------------------------------------------
def _same_bits(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return (
        a.dtype == b.dtype
        and a.shape == b.shape
        and np.ascontiguousarray(a).tobytes() == np.ascontiguousarray(b).tobytes()
    )


@dataclass
class ReplayResult:
    """What :func:`replay` found: ``ok`` (no difference, or not checked), the first difference
    (``{"episode", "step", "agent", "field", "recorded", "replayed"}``) and the version note."""

    ok: bool
    episodes: int
    steps: int
    first_difference: dict | None = None
    version_note: str = ""


def _compare(rec_val, new_val, where: dict, fieldname: str):
    """None if ``new_val`` is bit for bit ``rec_val`` (after a lossless cast to the recorded
    dtype), else the difference record."""
    if isinstance(rec_val, str) or isinstance(new_val, str):
        same = rec_val == new_val
    else:
        r, n = np.asarray(rec_val), np.asarray(new_val)
        if n.dtype != r.dtype:
            cast = n.astype(r.dtype)
            same = _same_bits(cast.astype(n.dtype), n) and _same_bits(cast, r)
        else:
            same = _same_bits(n, r)
    if same:
        return None
    return dict(where, field=fieldname, recorded=_show(rec_val), replayed=_show(new_val))


def _show(v):
    if isinstance(v, str):
        return v
    a = np.asarray(v)
    return a.tolist() if a.ndim else a.item()


def _step_diffs(ep_obs, ep_infos, ep_strings, t: int, obs, info, where):
    yield _compare(ep_obs[t], obs, where, "observation")
    nums, strs = split_info(info)
    # every recorded key must be replayed; a key the env added since the recording was made has
    # nothing to be compared with
    for k in sorted(ep_infos):
        if k not in nums:
            yield dict(where, field=f"info[{k!r}]", recorded="<present>", replayed="<absent>")
            continue
        yield _compare(ep_infos[k][t], nums[k], where, f"info[{k!r}]")
    for k in sorted(set(ep_strings) | set(strs)):
        rec = ep_strings[k][t] if k in ep_strings else "<absent>"
        yield _compare(rec, strs.get(k, "<absent>"), where, f"info[{k!r}]")


def replay(path, *, check: bool = False, render: bool = False) -> ReplayResult:
    """Re-simulate a recording's actions from its seeds (in a window if ``render``); with
    ``check`` stop at the first value that is not bit for bit the recorded one."""
    rec = as_recording(path)
    note = rec.version_note()
    env = rec.make_env(render_mode="human" if render else None)
    steps = 0
    try:
        for e, ep in enumerate(rec.episodes):
            if rec.kind == "gymnasium":
                obs, info = env.reset(seed=ep.seed, options=ep.options)
                diff = (
                    _first(
                        _step_diffs(
                            ep.observations, ep.infos, ep.strings, 0, obs, info, dict(episode=e, step=0, agent=None)
                        )
                    )
                    if check
                    else None
                )
                if diff:
                    return ReplayResult(False, e + 1, steps, diff, note)
                for t in range(ep.steps):
                    obs, r, term, trunc, info = env.step(ep.actions[t])
                    steps += 1
                    if not check:
                        continue
                    where = dict(episode=e, step=t + 1, agent=None)
                    cands = [_compare(ep.rewards[t], np.float64(r), where, "reward")]
                    last_cut = t == ep.steps - 1 and ep.ended_by != "env"
                    if not last_cut:
                        cands += [
                            _compare(ep.terminations[t], np.bool_(term), where, "terminated"),
                            _compare(ep.truncations[t], np.bool_(trunc), where, "truncated"),
                        ]
                    diff = _first(
                        _step_diffs(ep.observations, ep.infos, ep.strings, t + 1, obs, info, where)
                    ) or _first(iter(cands))
                    if diff:
                        return ReplayResult(False, e + 1, steps, diff, note)
                    if (term or trunc) and t < ep.steps - 1:
                        return ReplayResult(
                            False,
                            e + 1,
                            steps,
                            dict(
                                where,
                                field="episode end",
                                recorded=f"{ep.steps} steps",
                                replayed=f"ended after {t + 1}",
                            ),
                            note,
                        )
            else:
                obs, infos = env.reset(seed=ep.seed, options=ep.options)
                agents = list(ep.actions)
                if check:
                    for a in agents:
                        diff = _first(
                            _step_diffs(
                                ep.observations[a],
                                ep.infos[a],
                                ep.strings[a],
                                0,
                                obs[a],
                                infos[a],
                                dict(episode=e, step=0, agent=a),
                            )
                        )
                        if diff:
                            return ReplayResult(False, e + 1, steps, diff, note)
                for t in range(ep.steps):
                    obs, rew, terms, truncs, infos = env.step({a: ep.actions[a][t] for a in agents})
                    steps += 1
                    if not check:
                        continue
                    last_cut = t == ep.steps - 1 and ep.ended_by != "env"
                    for a in agents:
                        where = dict(episode=e, step=t + 1, agent=a)
                        cands = [_compare(ep.rewards[a][t], np.float64(rew[a]), where, "reward")]
                        if not last_cut:
                            cands += [
                                _compare(ep.terminations[a][t], np.bool_(terms[a]), where, "terminated"),
                                _compare(ep.truncations[a][t], np.bool_(truncs[a]), where, "truncated"),
                            ]
                        diff = _first(
                            _step_diffs(ep.observations[a], ep.infos[a], ep.strings[a], t + 1, obs[a], infos[a], where)
                        ) or _first(iter(cands))
                        if diff:
                            return ReplayResult(False, e + 1, steps, diff, note)
                    if not env.agents and t < ep.steps - 1:
                        return ReplayResult(
                            False,
                            e + 1,
                            steps,
                            dict(
                                episode=e,
                                step=t + 1,
                                agent=None,
                                field="episode end",
                                recorded=f"{ep.steps} steps",
                                replayed=f"ended after {t + 1}",
                            ),
                            note,
                        )
    finally:
        env.close()
    return ReplayResult(True, len(rec.episodes), steps, None, note)


def _first(diffs):
    for d in diffs:
        if d:
            return d
    return None
