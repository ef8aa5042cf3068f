"""Language metrics for generated route descriptions: BLEU-1..4, METEOR, ROUGE-L, CIDEr, SPICE.

Scoring goes through pycocoevalcap (the coco-caption code that LANA's ``r2r/cap_eval/COCOEvalCap.py``
wraps), corpus-level the way coco-caption computes it:

- text is lower-cased and tokenized by Stanford's PTBTokenizer (the ``stanford-corenlp-3.4.1.jar``
  pycocoevalcap ships), and coco-caption's punctuation tokens are dropped;
- BLEU-n: corpus BLEU over all ids, brevity penalty on the *closest* reference length
  (``Bleu(4)``, ``option='closest'``);
- METEOR 1.5 (``meteor-1.5.jar -l en -norm``): per-segment statistics are pooled into one corpus score
  by the jar's ``EVAL`` command, not by averaging segments;
- ROUGE-L (beta 1.2) and CIDEr (pycocoevalcap's ``Cider``, which is CIDEr-D: sigma 6, clipped counts,
  ×10): the mean of per-id scores. CIDEr's IDF comes from the references of the ids being scored, so
  one id alone always scores CIDEr 0: score a corpus, not one sentence;
- SPICE: the mean of per-id F-scores, computed only when the Stanford CoreNLP 3.6.0 jars it needs are in
  pycocoevalcap's ``spice/lib`` (they come from a download that `language_metrics` never tries).
  Otherwise ``spice`` is ``None`` and ``unavailable["spice"]`` says why. It is never 0.

We run the two Java tools through our own thin wrappers around pycocoevalcap's jars, with the same
command lines and protocol, to avoid the failures that coco-caption users report:

- PTBTokenizer writes its temporary file into the package directory (fails on a read-only install,
  tylin/coco-caption#48, and leaks the file when it crashes). Ours writes to a private temp directory and
  checks that it gets back one line per sentence; coco-caption's ``zip`` would truncate silently.
- METEOR's "Broken pipe" / ``could not convert string to float`` (tylin/coco-caption#17,
  salaniz/pycocoevalcap#19, Maluuba/nlg-eval#58, #91) comes from a JVM that died or failed to start
  (``-Xmx2G``, no java, a path with spaces), or from a newline in a sentence that knocks the line protocol
  out of step. Hangs come from blocking reads on a dead or stalled process while its stderr pipe is never
  drained. Ours strips newlines and ``|||`` from segments, sends stderr to a file, reads stdout on a
  thread with a timeout, and turns every failure into an `ExternalToolError` that quotes Java's stderr.
- Locale: the JVM runs with ``-Dfile.encoding=UTF-8 -Duser.language=en -Duser.country=US``, so non-ASCII
  text survives a C/POSIX locale and numbers never come back with a decimal comma.

Java must be on PATH (or in ``$JAVA_HOME/bin``). Without it `language_metrics` raises `JavaNotFoundError`.
"""
from __future__ import annotations

import json
import math
import os
import queue
import shutil
import subprocess
import tempfile
import threading
from pathlib import Path
from typing import Any, Hashable, Mapping, Sequence

from ..errors import DataError, LanaExplainError

__all__ = [
    "LANGUAGE_KEYS",
    "ExternalToolError",
    "JavaNotFoundError",
    "language_metrics",
    "ptb_tokenize",
    "spice_status",
    "find_java",
]

LANGUAGE_KEYS = ("bleu_1", "bleu_2", "bleu_3", "bleu_4", "meteor", "rouge_l", "cider", "spice")

# coco-caption's PTBTokenizer.PUNCTUATIONS
_PUNCTUATIONS = frozenset(["''", "'", "``", "`", "-LRB-", "-RRB-", "-LCB-", "-RCB-",
                           ".", "?", "!", ",", ":", "-", "--", "...", ";"])
_JVM_FLAGS = ["-Dfile.encoding=UTF-8", "-Dsun.stdout.encoding=UTF-8", "-Duser.language=en",
              "-Duser.country=US"]
_SPICE_CORENLP = ("stanford-corenlp-3.6.0.jar", "stanford-corenlp-3.6.0-models.jar")


class ExternalToolError(LanaExplainError):
    """An external scorer (Java PTBTokenizer, METEOR, SPICE) failed or is missing."""


class JavaNotFoundError(ExternalToolError):
    """No Java runtime: PTBTokenizer and METEOR (pycocoevalcap) need one."""


def _pycocoevalcap_dir() -> Path:
    try:
        import pycocoevalcap
    except ImportError as exc:  # pragma: no cover - a declared dependency
        raise ExternalToolError("pycocoevalcap is not installed (pip install pycocoevalcap)") from exc
    if getattr(pycocoevalcap, "__file__", None):
        return Path(pycocoevalcap.__file__).resolve().parent
    return Path(next(iter(pycocoevalcap.__path__))).resolve()  # a namespace package (no __init__.py)


def find_java() -> str:
    """Path of the ``java`` executable (PATH first, then $JAVA_HOME/bin), or raise JavaNotFoundError."""
    java = shutil.which("java")
    if java is None and os.environ.get("JAVA_HOME"):
        cand = Path(os.environ["JAVA_HOME"]) / "bin" / "java"
        if cand.is_file() and os.access(cand, os.X_OK):
            java = str(cand)
    if java is None:
        raise JavaNotFoundError(
            "Java was not found (no 'java' on PATH and no $JAVA_HOME/bin/java): the language metrics use "
            "pycocoevalcap's Java PTBTokenizer and METEOR 1.5. Install a Java runtime (8 or newer, e.g. "
            "apt-get install default-jre-headless) and try again."
        )
    return java


def _tail(path: Path, n: int = 2000) -> str:
    try:
        text = path.read_text(encoding="utf-8", errors="replace")
    except OSError:
        return ""
    text = text.strip()
    return text[-n:] if text else "(nothing on stderr)"


# --------------------------------------------------------------------------------- tokenizer
def _clean(s: str) -> str:
    return " ".join(s.replace("\r", " ").replace("\n", " ").split())


def ptb_tokenize(sentences: Sequence[str], *, timeout: float = 300.0) -> list[str]:
    """coco-caption tokenization: Stanford PTBTokenizer (lower-cased), punctuation tokens removed.

    Returns one string of space-separated tokens per input sentence, in order.
    """
    if not sentences:
        return []
    java = find_java()
    jar = _pycocoevalcap_dir() / "tokenizer" / "stanford-corenlp-3.4.1.jar"
    if not jar.is_file():
        raise ExternalToolError(f"{jar}: pycocoevalcap's PTBTokenizer jar is missing")
    lines = [_clean(s) for s in sentences]
    with tempfile.TemporaryDirectory(prefix="lana_ptb_") as tmp:
        src = Path(tmp) / "sentences.txt"
        src.write_text("\n".join(lines) + "\n", encoding="utf-8")
        err = Path(tmp) / "stderr.txt"
        cmd = [java, *_JVM_FLAGS, "-cp", str(jar), "edu.stanford.nlp.process.PTBTokenizer",
               "-preserveLines", "-lowerCase", "-encoding", "utf-8", str(src)]
        try:
            with open(err, "wb") as ferr:
                proc = subprocess.run(cmd, stdout=subprocess.PIPE, stderr=ferr, stdin=subprocess.DEVNULL,
                                      timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            raise ExternalToolError(f"PTBTokenizer (java) did not finish within {timeout:.0f} s") from None
        except OSError as exc:
            raise ExternalToolError(f"could not run PTBTokenizer with {java}: {exc}") from exc
        if proc.returncode != 0:
            raise ExternalToolError(f"PTBTokenizer (java) exited with status {proc.returncode}: {_tail(err)}")
        out = proc.stdout.decode("utf-8", errors="replace").split("\n")
    if out and out[-1] == "":
        out = out[:-1]
    if len(out) != len(lines):
        raise ExternalToolError(f"PTBTokenizer returned {len(out)} lines for {len(lines)} sentences")
    return [" ".join(w for w in line.rstrip().split(" ") if w and w not in _PUNCTUATIONS) for line in out]


# ------------------------------------------------------------------------------------ METEOR
class _LineReader:
    """Drains a pipe on a daemon thread so that neither side of the pipe can block the other."""

    def __init__(self, stream) -> None:
        self._q: queue.Queue = queue.Queue()
        self._t = threading.Thread(target=self._run, args=(stream,), daemon=True)
        self._t.start()

    def _run(self, stream) -> None:
        try:
            for line in iter(stream.readline, b""):
                self._q.put(line)
        finally:
            self._q.put(None)

    def readline(self, timeout: float) -> str | None:
        try:
            line = self._q.get(timeout=timeout)
        except queue.Empty:
            raise TimeoutError from None
        return None if line is None else line.decode("utf-8", errors="replace").strip()


def _meteor_segment(s: str) -> str:
    return " ".join(_clean(s).replace("|||", " ").split())


def meteor_score(hypotheses: Sequence[str], references: Sequence[Sequence[str]], *,
                 timeout: float = 600.0) -> float:
    """Corpus METEOR 1.5 exactly as pycocoevalcap's ``Meteor.compute_score`` (SCORE per segment, one EVAL).

    Inputs should already be PTB-tokenized, as coco-caption does.
    """
    if len(hypotheses) != len(references):
        raise DataError(f"METEOR: {len(hypotheses)} hypotheses for {len(references)} reference sets")
    if not hypotheses:
        raise DataError("METEOR: nothing to score")
    java = find_java()
    mdir = _pycocoevalcap_dir() / "meteor"
    jar = mdir / "meteor-1.5.jar"
    if not jar.is_file():
        raise ExternalToolError(f"{jar}: pycocoevalcap's METEOR jar is missing")
    cmd = [java, "-Xmx2G", *_JVM_FLAGS, "-jar", str(jar), "-", "-", "-stdio", "-l", "en", "-norm"]
    with tempfile.TemporaryDirectory(prefix="lana_meteor_") as tmp:
        err = Path(tmp) / "stderr.txt"
        with open(err, "wb") as ferr:
            try:
                proc = subprocess.Popen(cmd, cwd=str(mdir), stdin=subprocess.PIPE, stdout=subprocess.PIPE,
                                        stderr=ferr)
            except OSError as exc:
                raise ExternalToolError(f"could not start METEOR with {java}: {exc}") from exc
            reader = _LineReader(proc.stdout)
            deadline = _Deadline(timeout)

            def fail(what: str) -> ExternalToolError:
                proc.kill()
                proc.wait()
                return ExternalToolError(f"METEOR (java -jar {jar.name}) {what}; exit status "
                                         f"{proc.returncode}; java said: {_tail(err)}")

            def send(line: str) -> None:
                try:
                    proc.stdin.write((line + "\n").encode("utf-8"))
                    proc.stdin.flush()
                except (BrokenPipeError, OSError):
                    raise fail("stopped reading its input (broken pipe)") from None

            def recv() -> str:
                try:
                    line = reader.readline(deadline.left())
                except TimeoutError:
                    raise fail(f"gave no answer within {timeout:.0f} s") from None
                if line is None:
                    raise fail("exited early")
                return line

            def number(line: str) -> float:
                try:
                    return float(line)
                except ValueError:
                    raise fail(f"answered {line[:200]!r} where a score was expected") from None

            try:
                for hyp, refs in zip(hypotheses, references):
                    send(" ||| ".join(["SCORE", *(_meteor_segment(r) for r in refs), _meteor_segment(hyp)]))
                stats = [recv() for _ in hypotheses]
                send("EVAL ||| " + " ||| ".join(stats))
                for _ in hypotheses:
                    number(recv())  # per-segment scores; coco-caption reports the pooled one below
                score = number(recv())
            finally:
                if proc.poll() is None:
                    try:
                        proc.stdin.close()
                    except OSError:
                        pass
                    try:
                        proc.wait(timeout=10)
                    except subprocess.TimeoutExpired:
                        proc.kill()
                        proc.wait()
    return score


class _Deadline:
    def __init__(self, seconds: float) -> None:
        import time

        self._time = time.monotonic
        self._end = self._time() + seconds

    def left(self) -> float:
        return max(0.0, self._end - self._time())


# ------------------------------------------------------------------------------------- SPICE
def spice_status(spice_dir: str | os.PathLike | None = None) -> tuple[bool, str | None]:
    """Whether SPICE can run here: ``(True, None)`` or ``(False, reason)``. Never downloads anything."""
    sdir = Path(spice_dir) if spice_dir is not None else _pycocoevalcap_dir() / "spice"
    jar = sdir / "spice-1.0.jar"
    if not jar.is_file():
        return False, f"SPICE jar not found: {jar}"
    missing = [name for name in _SPICE_CORENLP if not (sdir / "lib" / name).is_file()]
    if missing:
        return False, (f"SPICE needs the Stanford CoreNLP 3.6.0 jars {', '.join(missing)} in {sdir / 'lib'} "
                       "(pycocoevalcap downloads them from nlp.stanford.edu on first use; this toolkit never "
                       "downloads them). Copy them there to enable SPICE.")
    try:
        find_java()
    except JavaNotFoundError as exc:
        return False, str(exc)
    return True, None


def _spice(hyps: Mapping[Any, str], refs: Mapping[Any, list[str]], spice_dir: Path,
           timeout: float) -> float:
    """Mean SPICE F-score over ids, as pycocoevalcap's ``Spice.compute_score`` (no LMDB cache)."""
    java = find_java()
    keys = list(hyps)
    data = [{"image_id": i, "test": hyps[k], "refs": list(refs[k])} for i, k in enumerate(keys)]
    with tempfile.TemporaryDirectory(prefix="lana_spice_") as tmp:
        src, dst, err = Path(tmp) / "in.json", Path(tmp) / "out.json", Path(tmp) / "stderr.txt"
        src.write_text(json.dumps(data), encoding="utf-8")
        cmd = [java, "-Xmx8G", *_JVM_FLAGS, "-jar", str(spice_dir / "spice-1.0.jar"), str(src),
               "-out", str(dst), "-subset", "-silent"]
        try:
            with open(err, "wb") as ferr:
                proc = subprocess.run(cmd, cwd=str(spice_dir), stdin=subprocess.DEVNULL,
                                      stdout=subprocess.DEVNULL, stderr=ferr, timeout=timeout, check=False)
        except subprocess.TimeoutExpired:
            raise ExternalToolError(f"SPICE did not finish within {timeout:.0f} s") from None
        if proc.returncode != 0 or not dst.is_file():
            raise ExternalToolError(f"SPICE exited with status {proc.returncode}: {_tail(err)}")
        results = json.loads(dst.read_text(encoding="utf-8"))
    fs = []
    for item in results:
        try:
            fs.append(float(item["scores"]["All"]["f"]))
        except (KeyError, TypeError, ValueError):
            fs.append(math.nan)
    vals = [f for f in fs if not math.isnan(f)]
    if not vals:
        raise ExternalToolError("SPICE returned no scores")
    return sum(vals) / len(vals)


# ------------------------------------------------------------------------------------ the API
def _validate(candidates: Mapping[Hashable, str], references: Mapping[Hashable, Sequence[str]]) -> list:
    if not isinstance(candidates, Mapping) or not isinstance(references, Mapping):
        raise DataError("candidates and references must be dicts keyed by id "
                        f"(got {type(candidates).__name__} and {type(references).__name__})")
    if not candidates:
        raise DataError("no candidates to score")
    only_c = [k for k in candidates if k not in references]
    only_r = [k for k in references if k not in candidates]
    if only_c or only_r:
        parts = []
        if only_c:
            parts.append(f"candidate ids without references: {_ids(only_c)}")
        if only_r:
            parts.append(f"reference ids without a candidate: {_ids(only_r)}")
        raise DataError("candidate and reference ids do not match; " + "; ".join(parts))
    for k, c in candidates.items():
        if not isinstance(c, str):
            raise DataError(f"candidate {k!r} is a {type(c).__name__}, expected a string")
        if not c.strip():
            raise DataError(f"candidate {k!r} is empty")
    for k, refs in references.items():
        if isinstance(refs, str) or not isinstance(refs, Sequence):
            raise DataError(f"references for {k!r} must be a list of strings, not a {type(refs).__name__}")
        if not refs:
            raise DataError(f"references for {k!r} are empty: each id needs at least one reference")
        for j, r in enumerate(refs):
            if not isinstance(r, str):
                raise DataError(f"reference {j} for {k!r} is a {type(r).__name__}, expected a string")
            if not r.strip():
                raise DataError(f"reference {j} for {k!r} is empty")
    return list(candidates)


def _ids(ids: list, limit: int = 5) -> str:
    shown = ", ".join(repr(i) for i in ids[:limit])
    return shown + (f" and {len(ids) - limit} more" if len(ids) > limit else "")


def language_metrics(
    candidates: Mapping[Hashable, str],
    references: Mapping[Hashable, Sequence[str]],
    *,
    spice: bool = True,
    spice_dir: str | os.PathLike | None = None,
    timeout: float = 600.0,
    metrics: Sequence[str] | None = None,
) -> dict:
    """Corpus-level coco-caption metrics of generated instructions against their references.

    `candidates`: id → the generated text; `references`: id → one or more reference texts (an R2R path
    has three). The ids must match exactly. Returns ``bleu_1 .. bleu_4, meteor, rouge_l, cider, spice``
    (floats; ``spice`` is ``None`` when it can't run) and ``unavailable``: metric → reason for each
    ``None``. Set ``spice=False`` to skip SPICE. `timeout` bounds each Java step, in seconds.
    `metrics`: compute only these (a subset of `LANGUAGE_KEYS`); the others are left out of the result,
    so a BLEU-4 / CIDEr summary runs no METEOR (its JVM start and paraphrase tables take ~20 s).

    Raises `DataError` for mismatched ids, empty or non-string texts, `JavaNotFoundError` without Java,
    and `ExternalToolError` when a Java scorer fails.
    """
    keys = _validate(candidates, references)
    wanted = set(LANGUAGE_KEYS if metrics is None else metrics)
    if not wanted or wanted - set(LANGUAGE_KEYS):
        raise DataError(f"language metrics must be a non-empty subset of {', '.join(LANGUAGE_KEYS)}, "
                        f"not {sorted(metrics or [])}")
    find_java()
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.rouge.rouge import Rouge

    flat = [candidates[k] for k in keys]
    counts = [len(references[k]) for k in keys]
    for k in keys:
        flat.extend(references[k])
    toks = ptb_tokenize(flat, timeout=timeout)
    res: dict[int, list[str]] = {i: [toks[i]] for i in range(len(keys))}
    gts: dict[int, list[str]] = {}
    pos = len(keys)
    for i, n in enumerate(counts):
        gts[i] = toks[pos:pos + n]
        pos += n

    out: dict[str, Any] = {}
    if wanted & {"bleu_1", "bleu_2", "bleu_3", "bleu_4"}:
        bleu, _ = Bleu(4).compute_score(gts, res, verbose=0)
        out.update({f"bleu_{n + 1}": float(bleu[n]) for n in range(4) if f"bleu_{n + 1}" in wanted})
    if "meteor" in wanted:
        out["meteor"] = float(meteor_score([res[i][0] for i in range(len(keys))], [gts[i] for i in range(len(keys))],
                                           timeout=timeout))
    if "rouge_l" in wanted:
        out["rouge_l"] = float(Rouge().compute_score(gts, res)[0])
    if "cider" in wanted:
        out["cider"] = float(Cider().compute_score(gts, res)[0])
    out["unavailable"] = {}
    if "spice" not in wanted:
        return out
    out["spice"] = None
    if not spice:
        out["unavailable"]["spice"] = "SPICE not requested (spice=False)"
        return out
    ok, reason = spice_status(spice_dir)
    if not ok:
        out["unavailable"]["spice"] = reason
        return out
    sdir = Path(spice_dir) if spice_dir is not None else _pycocoevalcap_dir() / "spice"
    try:
        out["spice"] = float(_spice({i: res[i][0] for i in res}, gts, sdir, timeout))
    except ExternalToolError as exc:
        out["unavailable"]["spice"] = f"SPICE failed: {exc}"
    return out
