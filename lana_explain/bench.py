"""Performance measurements of the explanation engine (`lana-explain bench`, benchmarks/bench_explain.py).

Every figure is a ratio of two ways of doing the same work measured side by side in one run, with the
absolute times beside it: each way's fastest of a few runs, the two taken in turns (`_best_interleaved`).
Random weights are fine for timing (the paper preset has no trained weights here); the work is the
Explainer's own.

- `report`: an explained episode of 15 steps with a report (30 words) at every step: cached (r_t reused,
  K/V cache) vs `decode="full"` (r_t recomputed per report, E^l/D^l re-run over the prefix per word).
- `decode`: report decoding throughput at batch 1 and 16 (paper preset), its GFLOP/s (counted from the
  layer shapes) as a fraction of one `torch.matmul` of the decoder's FFN shape measured in the same run.
- `ig`: Integrated Gradients over the words of one step, n_steps = 50: all points in one batched forward
  vs one point at a time (Captum's internal_batch_size = 1).
- `batch`: explained toy val_unseen episodes per second, batched (16) vs one at a time; and on a 2-worker
  Dask LocalCluster vs one process.
"""
from __future__ import annotations

import gc
import os
import resource
import threading
import time
from typing import Callable

import numpy as np
import torch

__all__ = ["run_benchmarks", "decode_flops_per_token", "format_table", "bench_step_cost", "first_run_mb",
           "FIRST_RUN_CASES", "profile_ig", "random_agent"]


class PeakRSS:
    """Peak resident memory while a block runs, above the RSS at its start (MB), sampled every 2 ms
    from /proc/self/statm by a thread (ru_maxrss is the process's lifetime peak: not per case)."""

    def __init__(self, interval: float = 0.002) -> None:
        self.interval, self.start_mb, self.peak_mb = interval, 0.0, 0.0
        self._stop = threading.Event()

    @staticmethod
    def rss_mb() -> float:
        try:
            with open("/proc/self/statm") as f:
                return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE") / 2**20
        except (OSError, ValueError, IndexError):
            return _peak_mb()

    def _poll(self) -> None:
        while not self._stop.is_set():
            self.peak_mb = max(self.peak_mb, self.rss_mb())
            self._stop.wait(self.interval)

    def __enter__(self) -> "PeakRSS":
        gc.collect()
        self.start_mb = self.peak_mb = self.rss_mb()
        self._thread = threading.Thread(target=self._poll, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()
        self.peak_mb = max(self.peak_mb, self.rss_mb())

    @property
    def above_start_mb(self) -> float:
        return round(self.peak_mb - self.start_mb, 1)


def _sync() -> None:
    """Wait for queued GPU work (timings on a CUDA device), a no-op on CPU."""
    if torch.cuda.is_available() and torch.cuda.is_initialized():
        torch.cuda.synchronize()


def _timed(fn: Callable[[], object]) -> float:
    gc.collect()
    _sync()
    t0 = time.perf_counter()
    fn()
    _sync()
    return time.perf_counter() - t0


def _peak_above_start(fn: Callable[[], object]) -> float:
    """One more run under `PeakRSS` (kept out of the timed runs: the sampling thread costs time)."""
    with PeakRSS(interval=0.01) as m:
        fn()
    return m.above_start_mb


def _best(fn: Callable[[], object], repeats: int, memory: dict | None = None, key: str = "") -> float:
    """Fastest of `repeats` runs; with `memory`, memory[key] = the peak RSS above start of one more run (MB)."""
    times = [_timed(fn) for _ in range(repeats)]
    if memory is not None:
        memory[key] = _peak_above_start(fn)
    return min(times)


def _best_interleaved(runs: dict[str, Callable[[], object]], repeats: int, memory: dict | None = None
                      ) -> dict[str, float]:
    """Fastest of `repeats` runs of each way, taken in turns (a, b, a, b, ...): a slow spell of a shared
    machine falls on both sides of a ratio instead of on one (one machine here gave one IG case 0.16 s and
    0.52 s minutes apart). With `memory`, memory[name] as in `_best`."""
    times: dict[str, list[float]] = {name: [] for name in runs}
    for _ in range(repeats):
        for name, fn in runs.items():
            times[name].append(_timed(fn))
    if memory is not None:
        for name, fn in runs.items():
            memory[name] = _peak_above_start(fn)
    return {name: min(t) for name, t in times.items()}


def _peak_mb() -> float:
    """This process's peak resident memory: VmHWM (reset by exec; ru_maxrss of a child started by
    subprocess starts at its parent's peak), else ru_maxrss."""
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("VmHWM:"):
                    return int(line.split()[1]) / 1024
    except (OSError, ValueError):
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024


_DEVICE = "cpu"           # where run_benchmarks puts every model (--device)


def random_agent(preset: str, vocab, seed: int = 0):
    """A LANA agent of `preset` ("tiny" or "paper") with random weights (seeded), for timing."""
    from .agent import LanaAgent
    from .model import LanaConfig, LanaModel

    torch.manual_seed(seed)
    cfg = getattr(LanaConfig, preset)(len(vocab), 512, dropout=0.0)
    model = LanaModel(cfg).eval()
    return LanaAgent(model, vocab, name=f"random-{preset}", recipe="mt").to(_DEVICE)


def _never_stop(logits, rollout):
    """A policy for timing: the first candidate at every step (the budget ends the episode)."""
    return torch.full((logits.shape[0],), 36, dtype=torch.long)


def _report_runs(world, vocab, preset: str, steps: int = 15, words: int = 30):
    """{cached, full}: one explained episode each (a random `preset` agent, a report at every step)."""
    from .explain import Explainer

    agent = random_agent(preset, vocab)
    with torch.no_grad():      # every report runs to `words` words: a random model's EOS would make the
        agent.model.word_head[2].bias[agent.model.config.eos_id] = -1e4      # lengths, and so the ratio, a draw
    ep = max(world.episodes("val_unseen")[:50], key=lambda e: len(e.path))
    reports: dict = {}
    runs = {}
    for decode in ("cached", "full"):
        ex = Explainer(agent, world, attention=False, max_actions=steps, max_report_words=words, decode=decode,
                       report_guard=False)      # the two decoding paths themselves (the guard costs both alike)
        ex.settings.policy = _never_stop        # a callable policy: the rollout accepts one
        runs[decode] = lambda ex=ex, decode=decode: reports.__setitem__(decode, ex.run(ep))
    return runs, reports


def bench_report(world, vocab, preset: str, steps: int = 15, words: int = 30, repeats: int = 1) -> dict:
    runs, reports = _report_runs(world, vocab, preset, steps, words)
    mem: dict = {}
    out = {f"{decode}_s": round(t, 4) for decode, t in _best_interleaved(runs, repeats, mem).items()}
    out["peak_mb_above_start"] = mem
    a, b = reports["cached"], reports["full"]
    out["steps"] = len(a.steps)
    out["words"] = int(sum(len(s.report.words) for s in a.steps))
    out["speedup"] = round(out["full_s"] / out["cached_s"], 2)
    out["tokens_identical"] = all(x.report.words == y.report.words for x, y in zip(a.steps, b.steps))
    out["max_log_prob_diff"] = float(max(np.abs(x.report.log_probs - y.report.log_probs).max(initial=0.0)
                                         for x, y in zip(a.steps, b.steps)))
    return out


def decode_flops_per_token(cfg, n_words: int, n_steps: int) -> float:
    """Multiply-adds x 2 of one new word through E^l (causal), D^l and F^l with the K/V cache."""
    d, ff, v = cfg.d_model, cfg.d_ff, cfg.vocab_size
    enc = cfg.n_language_encoder_layers * (8 * d * d + 4 * n_words * d + 4 * d * ff)
    dec = cfg.n_language_decoder_layers * (12 * d * d + 4 * n_words * d + 4 * n_steps * d + 4 * d * ff)
    return float(enc + dec + 2 * d * d + 2 * d * v)


def _decode_run(agent, b: int, words: int = 30, route_steps: int = 8):
    """Greedy decoding of `b` random routes of `route_steps` states, `words` words each."""
    from .agent.describe import describe_states

    states = [torch.randn(route_steps, agent.model.config.d_model, device=agent.device) * 0.5 for _ in range(b)]
    n_tokens: dict = {}

    def run():
        ds = describe_states(agent.model, agent.vocab, states, max_len=words)
        n_tokens["steps"] = max(len(d.words) + (d.eos_log_prob is not None) for d in ds)   # the longest row
    return run, n_tokens


def bench_decode(vocab, batch_sizes=(1, 16), words: int = 30, route_steps: int = 8, repeats: int = 2) -> dict:
    agent = random_agent("paper", vocab)
    cfg = agent.model.config
    out = {}
    for b in batch_sizes:
        run, n_tokens = _decode_run(agent, b, words, route_steps)
        mem: dict = {}
        t = _best(run, repeats, mem, "run")
        steps = n_tokens["steps"]
        flops = sum(decode_flops_per_token(cfg, i + 1, route_steps) for i in range(steps)) * b
        out[f"b{b}"] = {"seconds": round(t, 4), "tokens_per_s": round(b * steps / t, 1),
                        "gflops": round(flops / t / 1e9, 2), "peak_mb_above_start": mem["run"]}
    x = torch.randn(16, cfg.d_model, device=agent.device)
    w = torch.randn(cfg.d_model, cfg.d_ff, device=agent.device)

    def mm():
        for _ in range(200):
            torch.matmul(x, w)
    t = _best(mm, 3)
    out["matmul_gflops_b16"] = round(200 * 2 * 16 * cfg.d_model * cfg.d_ff / t / 1e9, 2)
    for b in batch_sizes:
        out[f"b{b}"]["matmul_fraction"] = round(out[f"b{b}"]["gflops"] / out["matmul_gflops_b16"], 3)
    return out


def _ig_runs(world, agent, n_steps: int = 50):
    """{batched, one_point}: IG over the words of step 2 of val_unseen episode 0."""
    from .explain import Explainer
    from .explain.attribution import attribute, words_problem
    from .explain.context import candidate_token, step_context

    ex = Explainer(agent, world, attention=False)
    e = world.episodes("val_unseen")[0]
    ep = ex.run(e)
    t = min(2, len(ep.steps) - 1)
    ctx = step_context(agent.model, agent.vocab, world, e, ep.trajectory, t)
    problem = words_problem(agent.model, ctx, ep.episode.words)
    target = candidate_token(ctx, ep.steps[t].chosen)
    res: dict = {"words": int(ctx.tokens.shape[1])}

    def run(key, chunk):
        res[key] = attribute(problem, target, "integrated_gradients", n_steps=n_steps, internal_batch_size=chunk)
    return {"batched": lambda: run("b", n_steps), "one_point": lambda: run("o", 1)}, res


def bench_ig(world, agent, n_steps: int = 50, repeats: int = 2) -> dict:
    runs, res = _ig_runs(world, agent, n_steps)
    mem: dict = {}
    best = _best_interleaved(runs, repeats, mem)
    tb, to = best["batched"], best["one_point"]
    return {"n_steps": n_steps, "batched_s": round(tb, 4), "one_point_s": round(to, 4), "speedup": round(to / tb, 2),
            "peak_mb_above_start": mem,
            "same_scores": bool(np.allclose(res["b"].scores, res["o"].scores, atol=1e-4))}


_MATMUL_OPS = ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm")


def _matmul_gflops(m: int, k: int, n: int, seconds: float = 0.5) -> float:
    """torch.matmul (m, k) @ (k, n) GFLOP/s: the best of repeated calls for about `seconds`."""
    a, b = torch.randn(m, k, device=_DEVICE), torch.randn(k, n, device=_DEVICE)
    reps = max(1, int(seconds * 50e9 / (2 * m * k * n)))
    t = _best(lambda: [torch.matmul(a, b) for _ in range(reps)], 3)
    return 2 * m * k * n * reps / t / 1e9


def profile_ig(world, agent, n_steps: int = 50) -> dict:
    """Why batched IG stops near 2x on a CPU: both ways of `bench_ig` under torch.profiler (matmul FLOPs,
    matmul and total operator time, the heaviest operators), torch.matmul's rate at E^l's FFN shape for
    one point (L words) and for the batch (n_steps L), and the bound a perfect batch could reach: the
    one-point time over the batched run's matmul FLOPs at that rate (nothing else costing anything)."""
    from torch.profiler import ProfilerActivity, profile

    runs, res = _ig_runs(world, agent, n_steps)
    timed = _best_interleaved(runs, 2)
    cfg = agent.model.config
    words = res["words"]
    out: dict = {"n_steps": n_steps, "words": words, "d_model": cfg.d_model, "d_ff": cfg.d_ff,
                 "torch_threads": torch.get_num_threads(),
                 "matmul_gflops": {"one_point": round(_matmul_gflops(words, cfg.d_model, cfg.d_ff), 2),
                                   "batched": round(_matmul_gflops(n_steps * words, cfg.d_model, cfg.d_ff), 2)}}
    for name, fn in runs.items():
        with profile(activities=[ProfilerActivity.CPU], with_flops=True) as prof:
            fn()
        ev = prof.key_averages()
        self_s = {e.key: e.self_cpu_time_total / 1e6 for e in ev}
        mm_s = sum(self_s.get(k, 0.0) for k in _MATMUL_OPS)
        flops = sum(e.flops for e in ev if e.key in _MATMUL_OPS)
        total = sum(self_s.values())
        out[name] = {"seconds": round(timed[name], 4), "profiled_operator_s": round(total, 3),
                     "matmul_share": round(mm_s / total, 3), "matmul_gflop": round(flops / 1e9, 2),
                     "matmul_gflops": round(flops / mm_s / 1e9, 2) if mm_s else None,
                     "top_operators": {k: round(v / total, 3) for k, v in
                                       sorted(self_s.items(), key=lambda kv: -kv[1])[:6]}}
    out["speedup"] = round(timed["one_point"] / timed["batched"], 2)
    ideal = out["batched"]["matmul_gflop"] / out["matmul_gflops"]["batched"]
    out["perfect_batch_s"] = round(ideal, 6)
    out["speedup_bound"] = round(timed["one_point"] / ideal, 2)
    return out


def _batch_runs(world, agent, n: int = 100):
    """{batched, one_at_a_time}: the first `n` toy val_unseen episodes explained (no attention)."""
    from .explain import Explainer

    eps = world.episodes("val_unseen")[:n]
    ex = Explainer(agent, world, attention=False)
    return {"batched": lambda: ex.run_batch(eps, batch_size=16), "one_at_a_time": lambda: [ex.run(e) for e in eps]}, \
        ex, eps


# Each case of the tables, run once in a fresh process for its first-run working memory.
FIRST_RUN_CASES = ("report_paper.cached", "report_paper.full", "decode_paper.b1", "decode_paper.b16",
                   "ig.batched", "ig.one_point", "batch.batched", "batch.one_at_a_time")


def first_run_mb(case: str) -> dict:
    """Resident memory of one first run of `case` above the process's memory before it (MB), and the
    process's peak; the world, agent and inputs are built before the measurement starts."""
    from .agent import load_agent
    from .world import load_world

    if case not in FIRST_RUN_CASES:
        raise ValueError(f"unknown benchmark case {case!r} (one of {', '.join(FIRST_RUN_CASES)})")
    world, mt = load_world("toy"), load_agent("mt")
    group, name = case.split(".")
    if group == "report_paper":
        run = _report_runs(world, mt.vocab, "paper")[0][name]
    elif group == "decode_paper":
        run = _decode_run(random_agent("paper", mt.vocab), int(name[1:]))[0]
    elif group == "ig":
        run = _ig_runs(world, mt)[0][name]
    else:
        runs, ex, eps = _batch_runs(world, mt)
        for e in eps:                      # the houses' features, computed once, are not the case's memory
            world.features.get(e.scan, e.path[0])
        run = runs[name]
    with PeakRSS() as m:
        run()
    return {"first_run_mb": m.above_start_mb, "process_peak_mb": round(_peak_mb(), 1)}


def _fresh_process_memory(progress: Callable[[str], None]) -> dict:
    import json
    import subprocess
    import sys

    out = {}
    env = dict(os.environ, OMP_NUM_THREADS=str(torch.get_num_threads()), PYTHONWARNINGS="ignore")
    code = ("import json, sys, torch; torch.set_num_threads(int(sys.argv[2])); "
            "from lana_explain.bench import first_run_mb; print(json.dumps(first_run_mb(sys.argv[1])))")
    for case in FIRST_RUN_CASES:
        progress(f"first-run memory: {case} (fresh process)")
        r = subprocess.run([sys.executable, "-c", code, case, str(torch.get_num_threads())], env=env,
                           capture_output=True, text=True, timeout=1200)
        if r.returncode != 0:
            raise RuntimeError(f"first-run memory of {case} failed:\n{r.stderr[-2000:]}")
        out[case] = json.loads(r.stdout.strip().splitlines()[-1])
    return out


def bench_batch(world, agent, n: int = 100, dask_workers: int = 2, repeats: int = 2) -> dict:
    from .explain.batch import explain_split, explainer_spec, warm_worker

    runs, ex, eps = _batch_runs(world, agent, n)
    out: dict = {}
    mem: dict = {}
    best = _best_interleaved(runs, repeats, mem)
    out["batched_s"], out["one_at_a_time_s"] = round(best["batched"], 2), round(best["one_at_a_time"], 2)
    out["peak_mb_above_start"] = mem
    out["batched_episodes_per_s"] = round(n / out["batched_s"], 2)
    out["speedup"] = round(out["one_at_a_time_s"] / out["batched_s"], 2)
    try:
        import tempfile

        from distributed import Client, LocalCluster
    except ImportError:
        return out
    with tempfile.TemporaryDirectory() as tmp:
        out["single_process_s"] = round(_best(lambda: explain_split({agent.name: ex}, eps, f"{tmp}/one", batch_size=16,
                                                                   progress=False), 1, mem, "single_process"), 2)
        with LocalCluster(n_workers=dask_workers, threads_per_worker=1, processes=True,
                          dashboard_address=None) as cluster, Client(cluster) as client:
            spec = {agent.name: explainer_spec(ex, "mt", "toy")}
            client.run(warm_worker, spec[agent.name])     # workers load the agent and world before the clock
            t0 = time.perf_counter()
            explain_split({agent.name: ex}, eps, f"{tmp}/dask", batch_size=16, progress=False, client=client,
                          specs=spec, split="val_unseen")
            out["dask_s"] = round(time.perf_counter() - t0, 2)
        out["dask_workers"] = dask_workers
        out["dask_speedup"] = round(out["single_process_s"] / out["dask_s"], 2)
    return out


def bench_interactive(world, agent, candidates: int = 16) -> dict:
    """The notebook's costs on one episode, the longest of the first `candidates` toy val_unseen episodes
    (explained as `explain` does: a report at every step, the default attention views):
    ``explain_episode_s`` (Explainer.run of it), ``record_bytes`` (its line of episodes.jsonl),
    ``widget_step_s`` (the median over its steps of a StepExplorer's Python-side update of every panel when
    the slider moves to a step not shown before, on a warm process), ``compare_step_s`` (the same for a
    CompareWidget of LANA_mt and a copy of its episode by a second explainer, both columns) and
    ``playground_follow_s`` (the Playground's Follow of its instruction, to the live explorer's first step
    shown)."""
    from .explain import Explainer
    from .explain.batch import record_line
    from .widgets import CompareWidget, Playground, StepExplorer

    ex = Explainer(agent, world)
    episodes = world.episodes("val_unseen")[:candidates]
    longest = max(ex.run_batch(episodes), key=lambda e: len(e.steps))
    episode = next(e for e in episodes if e.instr_id == longest.instr_id)
    ex.run(episode)                                       # warm
    explain_s = _timed(lambda: ex.run(episode))
    ep = ex.run(episode)
    explorer = StepExplorer(ep, world, ex)
    steps = []
    for t in range(1, len(ep.steps)):
        t0 = time.perf_counter()
        explorer.slider.value = t                         # the observer redraws every panel
        steps.append(time.perf_counter() - t0)
        assert explorer.t == t
    other = Explainer(agent, world, speaker=agent, report_mode="segment").run(episode)   # a second column
    compare = CompareWidget([ep, other], world)
    compare_steps = []
    for t in range(1, len(ep.steps)):
        t0 = time.perf_counter()
        compare.slider.value = t
        compare_steps.append(time.perf_counter() - t0)
    play = Playground(ex, world)
    play.scan_select.value = episode.scan
    play.start_select.value = episode.path[0]
    play.instruction_text.value = episode.instruction
    follow_s = _timed(play.follow)
    return {"instr_id": ep.instr_id, "steps": len(ep.steps), "explain_episode_s": round(explain_s, 3),
            "record_bytes": len(record_line(ep.to_dict())), "widget_step_s": round(float(np.median(steps)), 3),
            "widget_step_max_s": round(max(steps), 3), "compare_step_s": round(float(np.median(compare_steps)), 3),
            "playground_follow_s": round(follow_s, 3)}


def run_benchmarks(quick: bool = False, progress: Callable[[str], None] = print, device: str = "cpu") -> dict:
    """All measurements on `device`; `quick` shrinks them (a smoke run, not for the table)."""
    global _DEVICE
    from .agent import load_agent
    from .arguments import check_device
    from .world import load_world

    _DEVICE = check_device(device)
    world = load_world("toy")
    mt = load_agent("mt").to(_DEVICE)
    r = {"torch_threads": torch.get_num_threads(), "device": _DEVICE,
         "device_name": torch.cuda.get_device_name(_DEVICE) if _DEVICE.startswith("cuda") else "cpu"}
    progress("report: tiny")
    r["report_tiny"] = bench_report(world, mt.vocab, "tiny", steps=4 if quick else 15, words=8 if quick else 30,
                                   repeats=1 if quick else 3)
    if not quick:
        progress("report: paper")
        r["report_paper"] = bench_report(world, mt.vocab, "paper", repeats=2)
        progress("decode throughput (paper)")
        r["decode_paper"] = bench_decode(mt.vocab)
    progress("integrated gradients")
    r["ig"] = bench_ig(world, mt, n_steps=8 if quick else 50, repeats=1 if quick else 7)
    if not quick:
        progress("integrated gradients (paper)")
        r["ig_paper"] = bench_ig(world, random_agent("paper", mt.vocab), n_steps=50, repeats=2)
    progress("notebook: an episode explained, its record, explorer and compare steps, Playground follow")
    r["interactive"] = bench_interactive(world, mt, candidates=4 if quick else 16)
    for k in ("widget_step_s", "compare_step_s", "playground_follow_s", "explain_episode_s", "record_bytes"):
        r[k] = r["interactive"][k]
    progress("batch explanation")
    r["batch"] = bench_batch(world, mt, n=6 if quick else 100, repeats=1 if quick else 2)
    r["peak_rss_mb"] = round(_peak_mb(), 1)
    if not quick and _DEVICE == "cpu":       # resident (host) memory: a CPU measurement
        r["first_run_memory"] = _fresh_process_memory(progress)
    paper = r.get("report_paper", r["report_tiny"])
    r["report_speedup_paper"] = paper["speedup"]
    r["report_tokens_identical"] = paper["tokens_identical"] and r["report_tiny"]["tokens_identical"]
    r["decode_matmul_fraction_b16"] = r.get("decode_paper", {}).get("b16", {}).get("matmul_fraction")
    r["ig_batched_speedup"] = r["ig"]["speedup"]
    r["batch_explain_speedup"] = r["batch"]["speedup"]
    r["dask_speedup"] = r["batch"].get("dask_speedup")
    return r


def format_table(r: dict) -> str:
    """The markdown table of a `run_benchmarks` result: each ratio against its target, times beside it."""
    rows = ["| measurement | ratio | target | absolute |", "| --- | ---: | ---: | --- |"]

    def row(what, ratio, target, absolute):
        ok = "" if ratio is None or target is None else (" ✓" if ratio >= target else " ✗")
        rows.append(f"| {what} | {'n/a' if ratio is None else ratio}{ok} | {target or '–'} | {absolute} |")
    for preset in ("paper", "tiny"):
        x = r.get(f"report_{preset}")
        if x:
            row(f"explained episode, {x['steps']} steps, a report at every step ({preset}): full / cached",
                x["speedup"], 10 if preset == "paper" else None,
                f"cached {x['cached_s']} s, full {x['full_s']} s; {x['words']} words; tokens identical: "
                f"{x['tokens_identical']}; peak +MB cached {x['peak_mb_above_start']['cached']}, "
                f"full {x['peak_mb_above_start']['full']}")
    d = r.get("decode_paper")
    if d:
        for b in ("b1", "b16"):
            row(f"report decoding at batch {b[1:]} (paper): GFLOP/s / torch.matmul GFLOP/s", d[b]["matmul_fraction"],
                0.3 if b == "b16" else None,
                f"{d[b]['tokens_per_s']} tokens/s, {d[b]['gflops']} GFLOP/s; matmul {d['matmul_gflops_b16']} GFLOP/s; "
                f"peak +{d[b]['peak_mb_above_start']} MB")
    for key, size in (("ig", "tiny, the shipped LANA_mt"), ("ig_paper", "paper")):
        ig = r.get(key)
        if ig:
            row(f"IG over instruction words, n_steps = {ig['n_steps']} ({size}): "
                "one point at a time / batched", ig["speedup"], 5,
                f"batched {ig['batched_s']} s, one point {ig['one_point_s']} s; same scores: {ig['same_scores']}; "
                f"peak +MB batched {ig['peak_mb_above_start']['batched']}, one point "
                f"{ig['peak_mb_above_start']['one_point']}")
    x = r.get("interactive")
    if x:
        row(f"notebook, one {x['steps']}-step episode ({x['instr_id']}): explorer step (median) <= 0.5 s",
            None, None, f"explorer step median {x['widget_step_s']} s (max {x['widget_step_max_s']} s); CompareWidget "
            f"step median {x['compare_step_s']} s; explained in "
            f"{x['explain_episode_s']} s; record {x['record_bytes']:,} bytes (target <= 300,000); Playground follow "
            f"{x['playground_follow_s']} s")
    b = r["batch"]
    row("explaining toy val_unseen episodes: one at a time / batched (16)", b["speedup"], None,
        f"batched {b['batched_s']} s ({b['batched_episodes_per_s']} episodes/s), one at a time {b['one_at_a_time_s']} s; "
        f"peak +MB batched {b['peak_mb_above_start']['batched']}, one at a time "
        f"{b['peak_mb_above_start']['one_at_a_time']}")
    if "dask_speedup" in b:
        row(f"batch explanation: 1 process / Dask LocalCluster of {b['dask_workers']} workers", b["dask_speedup"],
            None, f"1 process {b['single_process_s']} s, Dask {b['dask_s']} s")
    rows.append("")
    rows.append(f"device {r.get('device_name', 'cpu')}; torch threads {r['torch_threads']}; peak RSS of the whole run {r['peak_rss_mb']} MB; \"peak +MB\": "
                "the largest resident memory of one more run of a case, after its timed runs, above the memory at its "
                "start (sampled every 10 ms).")
    fresh = r.get("first_run_memory")
    if fresh:
        rows += ["", "First-run working memory, each case once in a fresh process (world, agent and inputs built "
                 "first; sampled every 2 ms):", "", "| case | first run, MB above the process before it | "
                 "process peak, MB |", "| --- | ---: | ---: |"]
        rows += [f"| {case} | {v['first_run_mb']} | {v['process_peak_mb']} |" for case, v in fresh.items()]
    return "\n".join(rows) + "\n"


def bench_step_cost(world, vocab, preset: str = "tiny", steps: int = 15,
                    lengths=(20, 50, 100, 150, 200), words: int = 30) -> dict:
    """Seconds of each explained step (action + report) against t, and of a whole 6-step episode against
    the instruction's length (random weights, max_words 256 so that 200 words fit)."""
    from .data.episodes import Episode
    from .explain import Explainer

    agent = random_agent(preset, vocab) if preset != "tiny" else None
    if agent is None:
        from .agent import LanaAgent
        from .model import LanaConfig, LanaModel

        torch.manual_seed(0)
        agent = LanaAgent(LanaModel(LanaConfig.tiny(len(vocab), 512, dropout=0.0, max_words=256)).eval(), vocab,
                          name="random-tiny", recipe="mt")
    base = max(world.episodes("val_unseen")[:50], key=lambda e: len(e.path))
    ex = Explainer(agent, world, attention=False, max_actions=steps, max_report_words=words)
    ex.settings.policy = _never_stop
    run = ex.start(base)
    per_step = []
    while not run.finished:
        t0 = time.perf_counter()
        run.step()
        per_step.append(round(time.perf_counter() - t0, 4))
    filler = base.instruction.split()
    by_length = {}
    for n in lengths:
        text = " ".join((filler * (n // max(len(filler), 1) + 1))[:n])
        ep = Episode(instr_id=f"len{n}_0", path_id=f"len{n}", scan=base.scan, path=base.path, heading=base.heading,
                     instruction=text)
        ex6 = Explainer(agent, world, attention=False, max_actions=6, max_report_words=words)
        ex6.settings.policy = _never_stop
        by_length[n] = round(_best(lambda: ex6.run(ep), 1), 4)
    return {"preset": preset, "per_step_s": per_step, "episode_s_by_words": by_length, "words_per_report": words}
