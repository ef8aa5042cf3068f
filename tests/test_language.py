"""`metrics.language`'s own Python, fast: the Java tools replaced by a fake `java` (a Python script that
logs its command line, working directory and input, and answers as PTBTokenizer / METEOR / SPICE do, or
fails on demand). The real jars are exercised in tests/test_metrics_language.py (slow: a JVM per call)."""
from __future__ import annotations

import json
import math
import os
import stat
import sys
import time

import pytest

from lana_explain.errors import DataError
from lana_explain.metrics import language as lang
from lana_explain.metrics.language import (ExternalToolError, JavaNotFoundError, find_java, language_metrics,
                                           ptb_tokenize, spice_status)

FAKE = r'''
import json, os, sys, time
log = os.environ["FAKE_JAVA_LOG"]
mode = os.environ.get("FAKE_JAVA_MODE", "")
def note(kind, value):
    with open(log, "a") as f:
        f.write(json.dumps([kind, value]) + "\n")
argv = sys.argv[1:]
note("argv", argv)
note("cwd", os.getcwd())
if "edu.stanford.nlp.process.PTBTokenizer" in argv:
    text = open(argv[-1], encoding="utf-8").read()
    note("ptb_input", text)
    if mode == "hang":
        time.sleep(30)
    if mode == "fail":
        sys.stderr.write("  tokenizer broke  \n")
        sys.exit(3)
    lines = text.split("\n")[:-1]
    if mode == "messy":                              # a tab, a carriage return, no final newline
        sys.stdout.write("a\tb  c \r\nd")
        sys.exit(0)
    if mode == "badbytes":
        sys.stdout.buffer.write(b"caf\xff \n")
        sys.exit(0)
    if mode == "extra":
        lines.append("more")
    keep = {"-LRB-", "-RRB-", "-LCB-", "-RCB-"}      # as PTBTokenizer's bracket tokens
    sys.stdout.write("".join(" ".join(t if t in keep else t.lower() for t in l.split(" ")) + " \n" for l in lines))
elif any(a.endswith("meteor-1.5.jar") for a in argv):
    n = 0
    for line in sys.stdin:
        line = line.rstrip("\n")
        note("meteor_in", line)
        if mode == "die":
            sys.stderr.write("meteor died")
            sys.exit(2)
        if mode == "hang":
            time.sleep(30)
        if line.startswith("SCORE"):
            n += 1
            print(f"stats {n}", flush=True)
        elif line.startswith("EVAL"):
            for k in range(n):
                print(f"0.{k + 1}", flush=True)
            print("abc" if mode == "garbage" else "0.625", flush=True)
elif any(a.endswith("spice-1.0.jar") for a in argv):
    src, dst = argv[argv.index("-jar") + 2], argv[argv.index("-out") + 1]
    data = json.load(open(src))
    note("spice_input", data)
    if mode in ("fail", "spicefail"):
        sys.stderr.write("no memory")
        sys.exit(1)
    if mode == "noout":
        sys.exit(0)
    scores = [{"image_id": d["image_id"], "scores": {"All": {"f": 0.25 * (d["image_id"] + 1)}}} for d in data]
    if mode == "partial":
        scores[0] = {"image_id": 0, "scores": {}}
        scores.append({"image_id": 9, "scores": {"All": {"f": "NaN"}}})
    if mode == "none":
        scores = [{"image_id": 0, "scores": None}]
    json.dump(scores, open(dst, "w"))
'''

FLAGS = ["-Dfile.encoding=UTF-8", "-Dsun.stdout.encoding=UTF-8", "-Duser.language=en", "-Duser.country=US"]


@pytest.fixture()
def java(tmp_path, monkeypatch):
    """The fake `java` on PATH; returns (path, read_log)."""
    bindir = tmp_path / "bin"
    bindir.mkdir()
    exe = bindir / "java"
    exe.write_text(f"#!{sys.executable}\n" + FAKE)
    exe.chmod(0o755)
    logf = tmp_path / "java.log"
    monkeypatch.setenv("FAKE_JAVA_LOG", str(logf))
    monkeypatch.setenv("PATH", str(bindir))
    monkeypatch.delenv("FAKE_JAVA_MODE", raising=False)

    def read(kind=None):
        if not logf.exists():
            return []
        rows = [json.loads(x) for x in logf.read_text().splitlines()]
        return [v for k, v in rows if k == kind] if kind else rows

    return str(exe), read


def coco_dir():
    return lang._pycocoevalcap_dir()


# ------------------------------------------------------------------ find_java

def test_find_java_on_path_then_java_home(tmp_path, monkeypatch, java):
    exe, _ = java
    assert find_java() == exe
    monkeypatch.setenv("PATH", str(tmp_path / "nothing"))
    home = tmp_path / "jdk"
    (home / "bin").mkdir(parents=True)
    monkeypatch.setenv("JAVA_HOME", str(home))
    msg = ("Java was not found (no 'java' on PATH and no $JAVA_HOME/bin/java): the language metrics use "
           "pycocoevalcap's Java PTBTokenizer and METEOR 1.5. Install a Java runtime (8 or newer, e.g. "
           "apt-get install default-jre-headless) and try again.")
    with pytest.raises(JavaNotFoundError) as e:        # no bin/java
        find_java()
    assert str(e.value) == msg
    (home / "bin" / "java").write_text("#!/bin/sh\n")
    with pytest.raises(JavaNotFoundError):             # not executable
        find_java()
    (home / "bin" / "java").chmod(0o755)
    assert find_java() == str(home / "bin" / "java")
    monkeypatch.setenv("JAVA_HOME", "")
    with pytest.raises(JavaNotFoundError):
        find_java()
    monkeypatch.delenv("JAVA_HOME")
    with pytest.raises(JavaNotFoundError):
        find_java()


def test_pycocoevalcap_dir_holds_the_jars():
    d = coco_dir()
    assert d.is_absolute() and (d / "tokenizer" / "stanford-corenlp-3.4.1.jar").is_file()
    assert (d / "meteor" / "meteor-1.5.jar").is_file()


def test_tail_of_a_stderr_file(tmp_path):
    p = tmp_path / "err"
    assert lang._tail(p) == ""
    p.write_text("  \n")
    assert lang._tail(p) == "(nothing on stderr)"
    p.write_text("x" * 10 + "y" * 2000 + "\n")
    assert lang._tail(p) == "y" * 2000
    assert lang._tail(p, 3) == "yyy"
    p.write_bytes(b"caf\xff\n")
    assert lang._tail(p) == "caf\ufffd"


# ------------------------------------------------------------------ PTBTokenizer

def test_ptb_tokenize_command_input_and_punctuation(java):
    exe, log = java
    assert ptb_tokenize([]) == []
    assert log() == []                                   # no Java started for nothing
    out = ptb_tokenize(["Go LEFT , then -LRB- stop -RRB- .", "up\nthe\r\nstairs  ''  `` x", "a ... b -- c ; d : e ! f ?"])
    assert out == ["go left then stop", "up the stairs x", "a b c d e f"]
    argv = log("argv")[0]
    jar = str(coco_dir() / "tokenizer" / "stanford-corenlp-3.4.1.jar")
    assert argv[:-1] == [*FLAGS, "-cp", jar, "edu.stanford.nlp.process.PTBTokenizer", "-preserveLines", "-lowerCase",
                         "-encoding", "utf-8"]
    assert os.path.basename(argv[-1]) == "sentences.txt" and os.path.basename(os.path.dirname(argv[-1])).startswith("lana_ptb_")
    assert not os.path.exists(argv[-1])                 # the temp directory is gone
    assert log("ptb_input") == ["Go LEFT , then -LRB- stop -RRB- .\nup the stairs '' `` x\na ... b -- c ; d : e ! f ?\n"]
    # coco-caption's other punctuation tokens
    assert ptb_tokenize(["' ` -LCB- -RCB- k"]) == ["k"]


def test_ptb_tokenize_runs_java_without_our_stdin_and_a_default_timeout(java, monkeypatch):
    seen = []
    real = lang.subprocess.run

    def run(cmd, **kw):
        seen.append({k: kw[k] for k in ("stdin", "timeout")})
        return real(cmd, **kw)

    monkeypatch.setattr(lang.subprocess, "run", run)
    ptb_tokenize(["a"])
    ptb_tokenize(["a"], timeout=7)
    assert seen == [{"stdin": lang.subprocess.DEVNULL, "timeout": 300.0}, {"stdin": lang.subprocess.DEVNULL, "timeout": 7}]


def test_ptb_tokenize_failures(java, monkeypatch, tmp_path):
    exe, log = java
    monkeypatch.setenv("FAKE_JAVA_MODE", "fail")
    with pytest.raises(ExternalToolError) as e:
        ptb_tokenize(["a"])
    assert str(e.value) == "PTBTokenizer (java) exited with status 3: tokenizer broke"
    monkeypatch.setenv("FAKE_JAVA_MODE", "extra")
    with pytest.raises(ExternalToolError) as e:
        ptb_tokenize(["a", "b"])
    assert str(e.value) == "PTBTokenizer returned 3 lines for 2 sentences"
    monkeypatch.setenv("FAKE_JAVA_MODE", "badbytes")          # bytes that are not UTF-8 are replaced
    assert ptb_tokenize(["x"]) == ["caf\ufffd"]
    monkeypatch.setenv("FAKE_JAVA_MODE", "messy")             # split on spaces only, the line's end stripped
    assert ptb_tokenize(["x", "y"]) == ["a\tb c", "d"]
    monkeypatch.setenv("FAKE_JAVA_MODE", "hang")
    t0 = time.monotonic()
    with pytest.raises(ExternalToolError) as e:
        ptb_tokenize(["a"], timeout=1.4)
    assert str(e.value) == "PTBTokenizer (java) did not finish within 1 s" and time.monotonic() - t0 < 20
    monkeypatch.setattr(lang, "find_java", lambda: str(tmp_path / "nojava"))
    with pytest.raises(ExternalToolError) as e:
        ptb_tokenize(["a"])
    assert str(e.value).startswith(f"could not run PTBTokenizer with {tmp_path / 'nojava'}: [Errno 2]")
    monkeypatch.setattr(lang, "_pycocoevalcap_dir", lambda: tmp_path)
    with pytest.raises(ExternalToolError) as e:
        ptb_tokenize(["a"])
    assert str(e.value) == f"{tmp_path / 'tokenizer' / 'stanford-corenlp-3.4.1.jar'}: pycocoevalcap's PTBTokenizer jar is missing"


# ------------------------------------------------------------------ METEOR

def test_meteor_protocol_command_and_pooled_score(java):
    exe, log = java
    score = lang.meteor_score(["go left", "up|||the\nstairs"], [["go left", "walk  left"], ["up the stairs"]])
    assert score == 0.625                           # the EVAL line's last answer, not a segment's
    jar = str(coco_dir() / "meteor" / "meteor-1.5.jar")
    assert log("argv")[0] == ["-Xmx2G", *FLAGS, "-jar", jar, "-", "-", "-stdio", "-l", "en", "-norm"]
    assert log("cwd")[0] == str(coco_dir() / "meteor")
    assert log("meteor_in") == ["SCORE ||| go left ||| walk left ||| go left", "SCORE ||| up the stairs ||| up the stairs",
                                "EVAL ||| stats 1 ||| stats 2"]


def test_meteor_failures_quote_java(java, monkeypatch, tmp_path):
    exe, log = java
    with pytest.raises(DataError) as e:
        lang.meteor_score(["a", "b"], [["a"]])
    assert str(e.value) == "METEOR: 2 hypotheses for 1 reference sets"
    with pytest.raises(DataError) as e:
        lang.meteor_score([], [])
    assert str(e.value) == "METEOR: nothing to score"
    monkeypatch.setenv("FAKE_JAVA_MODE", "die")
    with pytest.raises(ExternalToolError) as e:
        lang.meteor_score(["a"], [["a"]])
    assert str(e.value) == "METEOR (java -jar meteor-1.5.jar) exited early; exit status 2; java said: meteor died"
    monkeypatch.setenv("FAKE_JAVA_MODE", "garbage")
    with pytest.raises(ExternalToolError) as e:
        lang.meteor_score(["a"], [["a"]])
    assert str(e.value) == ("METEOR (java -jar meteor-1.5.jar) answered 'abc' where a score was expected; exit status "
                            "-9; java said: (nothing on stderr)")
    monkeypatch.setenv("FAKE_JAVA_MODE", "hang")
    with pytest.raises(ExternalToolError) as e:
        lang.meteor_score(["a"], [["a"]], timeout=1.4)
    assert str(e.value) == ("METEOR (java -jar meteor-1.5.jar) gave no answer within 1 s; exit status -9; java said: "
                            "(nothing on stderr)")
    monkeypatch.setattr(lang, "find_java", lambda: str(tmp_path / "nojava"))
    with pytest.raises(ExternalToolError) as e:
        lang.meteor_score(["a"], [["a"]])
    assert str(e.value).startswith(f"could not start METEOR with {tmp_path / 'nojava'}: [Errno 2]")
    monkeypatch.setattr(lang, "_pycocoevalcap_dir", lambda: tmp_path)
    with pytest.raises(ExternalToolError) as e:
        lang.meteor_score(["a"], [["a"]])
    assert str(e.value) == f"{tmp_path / 'meteor' / 'meteor-1.5.jar'}: pycocoevalcap's METEOR jar is missing"


def test_meteor_waits_600_s_by_default(java, monkeypatch):
    seen = []
    real = lang._Deadline
    monkeypatch.setattr(lang, "_Deadline", lambda seconds: seen.append(seconds) or real(seconds))
    lang.meteor_score(["a"], [["a"]])
    lang.meteor_score(["a"], [["a"]], timeout=9)
    assert seen == [600.0, 9]


def test_meteor_segment_and_clean():
    assert lang._clean(" a\r\nb\n\n c  ") == "a b c"
    assert lang._meteor_segment("a|||b ||| c\nd") == "a b c d"


def test_deadline_counts_down_to_zero():
    d = lang._Deadline(100)
    assert 99 < d.left() <= 100
    assert lang._Deadline(-5).left() == 0.0


def test_line_reader_reads_lines_then_none_and_times_out():
    r, w = os.pipe()
    reader = lang._LineReader(os.fdopen(r, "rb"))
    with pytest.raises(TimeoutError):
        reader.readline(0.05)
    os.write(w, b" 0.5 \r\ncaf\xc3\xa9\n")
    os.close(w)
    assert reader.readline(5) == "0.5" and reader.readline(5) == "café" and reader.readline(5) is None


# ------------------------------------------------------------------ SPICE

def test_spice_status_says_what_is_missing(tmp_path, monkeypatch, java):
    assert spice_status(tmp_path) == (False, f"SPICE jar not found: {tmp_path / 'spice-1.0.jar'}")
    (tmp_path / "spice-1.0.jar").write_bytes(b"")
    (tmp_path / "lib").mkdir()

    def need(names):
        return (False, f"SPICE needs the Stanford CoreNLP 3.6.0 jars {names} in {tmp_path / 'lib'} (pycocoevalcap "
                       "downloads them from nlp.stanford.edu on first use; this toolkit never downloads them). "
                       "Copy them there to enable SPICE.")

    assert spice_status(tmp_path) == need("stanford-corenlp-3.6.0.jar, stanford-corenlp-3.6.0-models.jar")
    (tmp_path / "lib" / "stanford-corenlp-3.6.0.jar").write_bytes(b"")
    assert spice_status(str(tmp_path)) == need("stanford-corenlp-3.6.0-models.jar")
    (tmp_path / "lib" / "stanford-corenlp-3.6.0-models.jar").write_bytes(b"")
    assert spice_status(tmp_path) == (True, None)
    monkeypatch.setenv("PATH", "")
    monkeypatch.delenv("JAVA_HOME", raising=False)
    ok, reason = spice_status(tmp_path)
    assert not ok and reason.startswith("Java was not found (no 'java' on PATH")
    # the default place: pycocoevalcap's spice directory (whose CoreNLP jars are not installed here)
    assert spice_status() == (False, f"SPICE jar not found: {coco_dir() / 'spice' / 'spice-1.0.jar'}") or \
        spice_status()[1].startswith(f"SPICE needs the Stanford CoreNLP 3.6.0 jars ")


@pytest.fixture()
def spice_dir(tmp_path):
    d = tmp_path / "spice"
    (d / "lib").mkdir(parents=True)
    for name in ("spice-1.0.jar", "lib/stanford-corenlp-3.6.0.jar", "lib/stanford-corenlp-3.6.0-models.jar"):
        (d / name).write_bytes(b"")
    return d


def test_spice_input_command_and_mean_f(java, spice_dir, monkeypatch):
    exe, log = java
    got = lang._spice({"a": "go left", "b": "up"}, {"a": ["go left", "walk"], "b": ["up"]}, spice_dir, 60)
    assert got == pytest.approx((0.25 + 0.5) / 2)
    argv = log("argv")[0]
    assert argv[:7] == ["-Xmx8G", *FLAGS, "-jar", str(spice_dir / "spice-1.0.jar")]
    assert os.path.basename(argv[7]) == "in.json" and argv[8] == "-out" and os.path.basename(argv[9]) == "out.json"
    assert argv[10:] == ["-subset", "-silent"] and log("cwd") == [str(spice_dir)]
    assert log("spice_input") == [[{"image_id": 0, "test": "go left", "refs": ["go left", "walk"]},
                                   {"image_id": 1, "test": "up", "refs": ["up"]}]]
    monkeypatch.setenv("FAKE_JAVA_MODE", "partial")   # a result without scores and a NaN one are left out
    assert lang._spice({"a": "x", "b": "y"}, {"a": ["x"], "b": ["y"]}, spice_dir, 60) == 0.5
    for mode, msg in [("none", "SPICE returned no scores"), ("fail", "SPICE exited with status 1: no memory"),
                      ("noout", "SPICE exited with status 0: (nothing on stderr)")]:
        monkeypatch.setenv("FAKE_JAVA_MODE", mode)
        with pytest.raises(ExternalToolError) as e:
            lang._spice({"a": "x"}, {"a": ["x"]}, spice_dir, 60)
        assert str(e.value) == msg


# ------------------------------------------------------------------ validation and language_metrics

@pytest.mark.parametrize("cands, refs, msg", [
    ([("a", "x")], {"a": ["x"]}, "candidates and references must be dicts keyed by id (got list and dict)"),
    ({"a": "x"}, None, "candidates and references must be dicts keyed by id (got dict and NoneType)"),
    ({}, {}, "no candidates to score"),
    ({"a": "x", "b": "y"}, {"a": ["x"]}, "candidate and reference ids do not match; candidate ids without references: 'b'"),
    ({f"k{i}": "x" for i in range(5)}, {},
     "candidate and reference ids do not match; candidate ids without references: 'k0', 'k1', 'k2', 'k3', 'k4'"),
    ({"a": "x"}, {"a": ["x"], "c": ["z"], 7: ["q"]},
     "candidate and reference ids do not match; reference ids without a candidate: 'c', 7"),
    ({"b": "x"}, {"c": ["x"]}, "candidate and reference ids do not match; candidate ids without references: 'b'; "
                               "reference ids without a candidate: 'c'"),
    ({f"k{i}": "x" for i in range(7)}, {"z": ["x"]},
     "candidate and reference ids do not match; candidate ids without references: 'k0', 'k1', 'k2', 'k3', 'k4' and 2 "
     "more; reference ids without a candidate: 'z'"),
    ({"a": 5}, {"a": ["x"]}, "candidate 'a' is a int, expected a string"),
    ({"a": " \n"}, {"a": ["x"]}, "candidate 'a' is empty"),
    ({"a": "x"}, {"a": "x"}, "references for 'a' must be a list of strings, not a str"),
    ({"a": "x"}, {"a": {"x"}}, "references for 'a' must be a list of strings, not a set"),
    ({"a": "x"}, {"a": []}, "references for 'a' are empty: each id needs at least one reference"),
    ({"a": "x"}, {"a": ["x", 3]}, "reference 1 for 'a' is a int, expected a string"),
    ({"a": "x"}, {"a": ["x", "  "]}, "reference 1 for 'a' is empty"),
])
def test_validation_messages(cands, refs, msg):
    with pytest.raises(DataError) as e:
        lang._validate(cands, refs)
    assert str(e.value) == msg


def test_validate_returns_the_candidate_ids_in_order():
    assert lang._validate({"b": "x", "a": "y"}, {"a": ["y"], "b": ("x",)}) == ["b", "a"]


CANDS = {"p1": "Go left .", "p2": "Turn right and wait ."}
REFS = {"p1": ["go left now .", "Walk left ."], "p2": ["turn right and wait by the door .", "turn right , wait"]}
# fake PTB: lower-cased, punctuation tokens dropped
GTS = {0: ["go left now", "walk left"], 1: ["turn right and wait by the door", "turn right wait"]}
RES = {0: ["go left"], 1: ["turn right and wait"]}


def test_language_metrics_tokenizes_once_and_scores_each_metric_on_the_right_texts(java, monkeypatch, capsys):
    from pycocoevalcap.bleu.bleu import Bleu
    from pycocoevalcap.cider.cider import Cider
    from pycocoevalcap.rouge.rouge import Rouge

    exe, log = java
    out = language_metrics(CANDS, REFS, spice=False)
    bleu, _ = Bleu(4).compute_score(GTS, RES, verbose=0)
    assert {k: out[k] for k in ("bleu_1", "bleu_2", "bleu_3", "bleu_4")} == \
        {f"bleu_{n + 1}": pytest.approx(float(bleu[n]), abs=1e-15) for n in range(4)}
    assert out["rouge_l"] == pytest.approx(float(Rouge().compute_score(GTS, RES)[0]), abs=1e-15)
    assert out["cider"] == pytest.approx(float(Cider().compute_score(GTS, RES)[0]), abs=1e-15)
    assert out["bleu_1"] > 0.5 and out["cider"] > 0.1 and out["meteor"] == 0.625
    assert out["spice"] is None and out["unavailable"] == {"spice": "SPICE not requested (spice=False)"}
    assert sorted(out) == sorted([*lang.LANGUAGE_KEYS, "unavailable"])
    # candidates first, then every reference, in one tokenizer call
    assert log("ptb_input") == ["Go left .\nTurn right and wait .\ngo left now .\nWalk left .\n"
                                "turn right and wait by the door .\nturn right , wait\n"]
    assert log("meteor_in") == ["SCORE ||| go left now ||| walk left ||| go left",
                                "SCORE ||| turn right and wait by the door ||| turn right wait ||| turn right and wait",
                                "EVAL ||| stats 1 ||| stats 2"]
    assert all(isinstance(out[k], float) for k in lang.LANGUAGE_KEYS if k != "spice")
    assert capsys.readouterr().out == ""                     # pycocoevalcap's BLEU asked to print nothing


def test_language_metrics_subsets_and_spice(java, monkeypatch, spice_dir, tmp_path):
    exe, log = java
    sub = language_metrics(CANDS, REFS, metrics=("bleu_2", "cider"))
    assert sorted(sub) == ["bleu_2", "cider", "unavailable"] and sub["unavailable"] == {}
    assert log("meteor_in") == []                      # no METEOR for a BLEU / CIDEr summary
    assert sorted(language_metrics(CANDS, REFS, metrics=["rouge_l"])) == ["rouge_l", "unavailable"]
    assert sorted(language_metrics(CANDS, REFS, metrics=["meteor"])) == ["meteor", "unavailable"]
    for k in ("bleu_1", "bleu_3", "bleu_4"):                  # each BLEU order alone
        assert sorted(language_metrics(CANDS, REFS, metrics=[k])) == [k, "unavailable"]
    for bad, shown in [(["bleu"], "['bleu']"), ([], "[]"), (("cider", "x"), "['cider', 'x']")]:
        with pytest.raises(DataError) as e:
            language_metrics(CANDS, REFS, metrics=bad)
        assert str(e.value) == ("language metrics must be a non-empty subset of bleu_1, bleu_2, bleu_3, bleu_4, "
                                f"meteor, rouge_l, cider, spice, not {shown}")
    # SPICE: the jars' directory given, the fake answering; the per-id F-scores 0.25, 0.5 averaged
    out = language_metrics(CANDS, REFS, metrics=["spice"], spice_dir=spice_dir)
    assert out == {"spice": pytest.approx(0.375), "unavailable": {}} and log("cwd")[-1] == str(spice_dir)
    assert log("spice_input")[0] == [{"image_id": 0, "test": "go left", "refs": GTS[0]},
                                     {"image_id": 1, "test": "turn right and wait", "refs": GTS[1]}]
    monkeypatch.setenv("FAKE_JAVA_MODE", "spicefail")
    out = language_metrics(CANDS, REFS, metrics=["spice"], spice_dir=str(spice_dir))
    assert out == {"spice": None, "unavailable": {"spice": "SPICE failed: SPICE exited with status 1: no memory"}}
    out = language_metrics(CANDS, REFS, metrics=["spice"], spice_dir=tmp_path)
    assert out == {"spice": None, "unavailable": {"spice": f"SPICE jar not found: {tmp_path / 'spice-1.0.jar'}"}}
    # without spice_dir: pycocoevalcap's own spice directory
    (spice_dir.parent / "tokenizer").mkdir()
    (spice_dir.parent / "tokenizer" / "stanford-corenlp-3.4.1.jar").write_bytes(b"")
    monkeypatch.setattr(lang, "_pycocoevalcap_dir", lambda: spice_dir.parent)
    monkeypatch.delenv("FAKE_JAVA_MODE")
    assert language_metrics({"a": "x"}, {"a": ["x"]}, metrics=["spice"]) == {"spice": 0.25, "unavailable": {}}
    assert log("cwd")[-1] == str(spice_dir)


def test_language_metrics_needs_java_before_anything_runs(monkeypatch, tmp_path):
    monkeypatch.setenv("PATH", str(tmp_path))
    monkeypatch.delenv("JAVA_HOME", raising=False)
    with pytest.raises(JavaNotFoundError):
        language_metrics(CANDS, REFS, metrics=["cider"])
    with pytest.raises(DataError):                    # validation first
        language_metrics({"a": ""}, {"a": ["x"]})


def test_language_metrics_passes_its_timeout_to_each_java_step(java, monkeypatch, spice_dir):
    seen = []
    for name in ("ptb_tokenize", "meteor_score", "_spice"):
        real = getattr(lang, name)

        def wrap(*a, _real=real, _name=name, **kw):
            seen.append((_name, kw.get("timeout", a[-1] if _name == "_spice" else None)))
            return _real(*a, **kw)

        monkeypatch.setattr(lang, name, wrap)
    language_metrics(CANDS, REFS, spice_dir=spice_dir)
    language_metrics(CANDS, REFS, spice_dir=spice_dir, timeout=77)
    assert seen == [("ptb_tokenize", 600.0), ("meteor_score", 600.0), ("_spice", 600.0),
                    ("ptb_tokenize", 77), ("meteor_score", 77), ("_spice", 77)]
