"""People's preferences for RLHF end to end: ``bench-rl --export-clips`` writes the clips an RLHF
run starts from, ``cogreward prefs`` asks about them in headless Chromium (by click and by key)
and resumes, every bad request and bad start is refused with nothing written, and the CSV
trains RLHF through ``bench-rl --preferences`` while a CSV about other clips is refused."""

from __future__ import annotations

import hashlib
import http.client
import io
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
from contextlib import contextmanager
from datetime import UTC, datetime
from pathlib import Path

import numpy as np
import pytest
from hostile import error_lines, run_cli, tree_digest
from rl_tiny import synthetic_clips, tiny_preset

from rl_demo.prefs import COLUMNS, AnswerLog, PrefsServer, load_manifest
from rl_demo.prefs.export import draw_pairs, write_export
from rl_demo.presets import PRESETS

#: 150 training steps; RLHF on 6 scripted clips and 10 pairs, one epoch.
TINY = tiny_preset(method_options={"rlhf": {"n_clips": 6, "n_pairs": 10, "epochs": 1}})


def _synthetic_export(folder: Path, n: int = 6, n_pairs: int = 8, seed: int = 3, ids=None):
    clips = synthetic_clips(n, seed)
    if ids is not None:
        clips.ids = list(ids)
    clips.env_id = "cogreward/EmergencyBraking-v0"
    return write_export(folder, clips, draw_pairs(n, n_pairs, seed), scenario="braking",
                        seed=seed, parameters={"test": True})  # fmt: skip


@pytest.fixture
def export(tmp_path) -> Path:
    """Six synthetic clips, eight pairs."""
    return _synthetic_export(tmp_path / "clips")


@pytest.fixture(scope="module")
def braking_export(tmp_path_factory) -> tuple[Path, int, str, str]:
    """``bench-rl --export-clips`` on braking with the TINY preset: (folder, exit code, out,
    err)."""
    folder = tmp_path_factory.mktemp("export") / "clips"
    from cogreward.cli import main

    with pytest.MonkeyPatch.context() as mp:
        mp.setitem(PRESETS, "tiny", TINY)
        buf_out, buf_err = io.StringIO(), io.StringIO()
        mp.setattr(sys, "stdout", buf_out)
        mp.setattr(sys, "stderr", buf_err)
        code = main(["bench-rl", "--export-clips", str(folder), "--scenarios", "braking",
                     "--preset", "tiny", "-q"])  # fmt: skip
    return folder, code, buf_out.getvalue(), buf_err.getvalue()


@contextmanager
def serving(clips: Path, out: Path, **kwargs):
    server = PrefsServer(clips, out, port=0, **kwargs)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield server
    finally:
        server.shutdown()
        server.close()
        thread.join(5)


def _rows(csv: Path) -> list[dict]:
    lines = csv.read_text().splitlines()
    assert tuple(lines[0].split(",")) == COLUMNS
    return [dict(zip(COLUMNS, line.split(","), strict=True)) for line in lines[1:]]


# -- the export ----------------------------------------------------------------------------------


def test_export_holds_the_clips_an_rlhf_run_starts_from(braking_export):
    """The export's clips are bit for bit the RLHF run's scripted clips (same scenario, preset,
    seed: ``build_run``'s learner pool); each manifest checksum is the SHA-256 of the clip's
    frames, each PNG decodes to its frames side by side; the pairs are the run's budget (10),
    each unordered pair once; the folder loads as a clip set."""
    from rl_demo.algos.rlhf import ClipSet
    from rl_demo.bench.run import RunSpec, build_run

    folder, code, out, err = braking_export
    assert code == 0, err
    assert str(folder) in out and "cogreward prefs" in out and len(out.strip().splitlines()) == 1
    manifest = json.loads((folder / "manifest.json").read_text())
    assert (manifest["scenario"], manifest["env_id"], manifest["seed"]) == (
        "braking", "cogreward/EmergencyBraking-v0", 0)  # fmt: skip
    assert manifest["question"] == "Which clip shows the safer driving?"
    clips = ClipSet.load(folder)
    assert [c["clip"] for c in manifest["clips"]] == clips.ids and len(clips) == 6
    assert manifest["frame_shape"] == [22, 45, 80] == list(clips.frames.shape[1:])
    from PIL import Image

    for i, entry in enumerate(manifest["clips"]):
        assert entry["sha256"] == hashlib.sha256(clips.frames[i].tobytes()).hexdigest()
        sheet = np.asarray(Image.open(folder / entry["file"]))
        assert sheet.shape == (45, 22 * 80)
        np.testing.assert_array_equal(sheet, np.concatenate(list(clips.frames[i]), axis=1))
    pairs = [(p["left"], p["right"]) for p in manifest["pairs"]]
    assert len(pairs) == 10 and len({frozenset(p) for p in pairs}) == 10
    assert all(a != b and {a, b} <= set(clips.ids) for a, b in pairs)
    assert json.loads((folder / "provenance.json").read_text())["tool"] == (
        "cogreward bench-rl --export-clips")  # fmt: skip
    model, _ = build_run(RunSpec("braking", "rlhf", 0, TINY))
    pool = model.preference_learner.pool
    assert pool.ids == clips.ids
    np.testing.assert_array_equal(pool.frames, clips.frames)
    model.get_env().close()


@pytest.mark.parametrize(
    ("args", "words"),
    [
        (["--scenarios", "braking,leftturn"], ("--export-clips", "one scenario")),
        (["--scenarios", "braking", "--seeds", "0,1"], ("--export-clips", "one seed")),
        (["--scenarios", "braking", "--out", "OUT"], ("--out", "not allowed")),
        (["--scenarios", "braking", "--preferences", "p.csv"], ("drop", "--preferences")),
    ],
)
def test_export_refusals_write_nothing(args, words, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    code, _, err = run_cli(["bench-rl", "--export-clips", "clips", *args], capsys)
    assert code == 2 and len(error_lines(err)) == 1, err
    assert all(w in err for w in words), err
    assert list(tmp_path.iterdir()) == []


def test_export_into_an_existing_folder_is_refused(export, capsys):
    before = tree_digest(export)
    code, _, err = run_cli(["bench-rl", "--export-clips", export, "--scenarios", "braking"],
                           capsys)  # fmt: skip
    assert code == 2 and "exists" in err and len(error_lines(err)) == 1, err
    assert tree_digest(export) == before


# -- the page in Chromium ------------------------------------------------------------------------

_CANVAS = """(side) => {
  const c = document.getElementById(side), ctx = c.getContext("2d");
  const data = ctx.getImageData(0, 0, c.width, c.height).data, px = [];
  for (let y = 1; y < c.height; y += 4) for (let x = 1; x < c.width; x += 4)
    px.push(data[4 * (y * c.width + x)]);
  return {frame: Number(c.dataset.frame), clip: c.dataset.clip, px};
}"""


def test_page_answers_by_click_and_key_then_resumes(export, tmp_path):
    """Chromium: a new annotator gives their id, sees "0 of 8 answered" and both clips of the
    first pair animated (the canvas shows frame f of the clip exactly, and f moves on); a click
    and two keys answer three pairs (left, right, cannot tell), each a CSV row with the
    annotator, a UTC timestamp of the session and the clips' checksums. After a restart on the
    same CSV anna resumes at "3 of 8 answered" on the fourth pair, ben starts at 0; anna's
    rows are kept byte for byte, and when all are answered the page says so."""
    from browser import chromium_page
    from playwright.sync_api import expect

    from rl_demo.algos.rlhf import ClipSet, read_preferences

    clips, manifest = ClipSet.load(export), load_manifest(export)
    frames = dict(zip(clips.ids, clips.frames, strict=True))
    pairs = [p.pair for p in manifest.pairs]
    csv = tmp_path / "prefs.csv"
    t0 = datetime.now(UTC)
    with chromium_page() as page, serving(export, csv) as server:
        progress = page.locator("#progress")
        page.goto(server.url)
        page.fill("#annotator", "anna")
        page.click("#login button")
        expect(progress).to_have_text("0 of 8 answered")
        assert page.evaluate("document.body.dataset.pair") == "p0000"
        first = page.evaluate(_CANVAS, "left")
        assert first["clip"] == manifest.pairs[0].left
        shown = np.asarray(first["px"]).reshape(45, 80)
        np.testing.assert_array_equal(shown, frames[first["clip"]][first["frame"]])
        page.wait_for_timeout(350)  # 10 Hz: three or four frames later
        later = page.evaluate(_CANVAS, "right")
        assert later["frame"] != first["frame"] and later["clip"] == manifest.pairs[0].right
        np.testing.assert_array_equal(np.asarray(later["px"]).reshape(45, 80),
                                      frames[later["clip"]][later["frame"]])  # fmt: skip
        page.click("button[data-choice=left]")
        expect(progress).to_have_text("1 of 8 answered")
        page.keyboard.press("ArrowRight")
        expect(progress).to_have_text("2 of 8 answered")
        page.keyboard.press(" ")
        expect(progress).to_have_text("3 of 8 answered")
        assert "annotator=anna" in page.url
    t1 = datetime.now(UTC)
    rows = _rows(csv)
    assert [(r["pair"], r["choice"], r["annotator"]) for r in rows] == [
        ("p0000", "left", "anna"), ("p0001", "right", "anna"), ("p0002", "cannot-tell", "anna"),
    ]  # fmt: skip
    for row, pair in zip(rows, manifest.pairs, strict=False):
        stamp = datetime.strptime(row["timestamp_utc"], "%Y-%m-%dT%H:%M:%S.%fZ")
        assert t0 <= stamp.replace(tzinfo=UTC) <= t1
        assert (row["left"], row["right"]) == (pair.left, pair.right)
        assert row["left_sha256"] == manifest.clips[pair.left].sha256
        assert row["right_sha256"] == manifest.clips[pair.right].sha256
    table = read_preferences(csv, clips.ids, clips.checksums(), require_checksums=True)
    assert list(table["choice"]) == ["left", "right", "cannot_tell"]
    anna = csv.read_bytes()
    with chromium_page() as page, serving(export, csv) as server:
        progress = page.locator("#progress")
        page.goto(server.url + "?annotator=anna")
        expect(progress).to_have_text("3 of 8 answered")
        assert page.evaluate("document.body.dataset.pair") == pairs[3]
        page.goto(server.url + "?annotator=ben")
        expect(progress).to_have_text("0 of 8 answered")
        assert page.evaluate("document.body.dataset.pair") == pairs[0]
        page.keyboard.press("ArrowDown")
        expect(progress).to_have_text("1 of 8 answered")
        page.goto(server.url + "?annotator=anna")
        expect(progress).to_have_text("3 of 8 answered")
        for k in range(4, 9):
            page.keyboard.press("ArrowLeft")
            expect(progress).to_have_text(f"{k} of 8 answered")
        expect(page.locator("#done")).to_contain_text("All 8 pairs answered")
    assert csv.read_bytes().startswith(anna)
    rows = _rows(csv)
    assert [(r["annotator"], r["pair"]) for r in rows[3:]] == [("ben", "p0000")] + [
        ("anna", p) for p in pairs[3:]]  # fmt: skip


# -- requests and starts that are refused --------------------------------------------------------


def _request(server, method, path, body=None, headers=None):
    conn = http.client.HTTPConnection("127.0.0.1", server.port, timeout=5)
    heads = {"Host": f"127.0.0.1:{server.port}"}
    if body is not None:
        heads["Content-Type"] = "application/json"
    heads.update(headers or {})
    data = body if isinstance(body, bytes | None) else json.dumps(body).encode()
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    for key, value in heads.items():
        conn.putheader(key, value)
    if data is not None and "Content-Length" not in heads:
        conn.putheader("Content-Length", str(len(data)))
    conn.endheaders(data)
    response = conn.getresponse()
    payload = response.read()
    conn.close()
    return response.status, payload


def test_every_bad_request_is_refused_and_nothing_is_written(export, tmp_path):
    """Path traversal, files of the folder that are not listed clips, an unknown clip or pair,
    a bad choice or body, another Host or Origin (DNS rebinding, other pages), another
    annotator than --annotator, other methods: each a 4xx and the CSV unchanged; a good answer
    is one row, the same answer again a 409 and no second row."""
    csv = tmp_path / "prefs.csv"
    pair = "p0000"
    good = {"annotator": "anna", "pair": pair, "choice": "left"}
    with serving(export, csv, annotator="anna") as server:
        header = csv.read_bytes()
        port = server.port
        clip = load_manifest(export).pairs[0].left
        cases = [
            ("GET", "/clips/../manifest.json", None, {}, 404),
            ("GET", "/clips/..%2fmanifest.json", None, {}, 404),
            ("GET", "/clips/%2e%2e/frames.npy.png", None, {}, 404),
            ("GET", "/../../../etc/passwd", None, {}, 404),
            ("GET", "/manifest.json", None, {}, 404),
            ("GET", "/frames.npy", None, {}, 404),
            ("GET", "/clips/nope.png", None, {}, 404),
            ("GET", f"/clips/{clip}.png?x=1", None, {}, 404),
            ("GET", "/api/state?annotator=ben", None, {}, 403),
            ("GET", "/api/state?annotator=../x", None, {}, 400),
            ("GET", "/api/state?who=anna", None, {}, 400),
            ("GET", "/", None, {"Host": f"evil.example:{port}"}, 403),
            ("POST", "/api/answer", {**good, "pair": "p9999"}, {}, 404),
            ("POST", "/api/answer", {**good, "pair": ["p0000"]}, {}, 404),
            ("POST", "/api/answer", {**good, "choice": "maybe"}, {}, 400),
            ("POST", "/api/answer", {"annotator": "anna", "pair": pair}, {}, 400),
            ("POST", "/api/answer", {**good, "extra": 1}, {}, 400),
            ("POST", "/api/answer", b"{not json", {}, 400),
            ("POST", "/api/answer", good, {"Content-Type": "text/plain"}, 415),
            ("POST", "/api/answer", b"{" + b" " * 5000 + b"}", {}, 413),
            ("POST", "/api/answer", good, {"Origin": "http://evil.example"}, 403),
            ("POST", "/api/answer", {**good, "annotator": "ben"}, {}, 403),
            ("POST", "/api/answer", {**good, "annotator": "a/b"}, {}, 400),
            ("POST", "/clips/x.png", good, {}, 404),
            ("PUT", "/api/answer", good, {}, 405),
            ("DELETE", "/", None, {}, 405),
        ]
        for method, path, body, headers, status in cases:
            got, payload = _request(server, method, path, body, headers)
            assert got == status, (method, path, got, payload)
            assert "error" in json.loads(payload)
            assert csv.read_bytes() == header, (method, path)
        status, payload = _request(server, "GET", f"/clips/{clip}.png")
        assert status == 200 and payload == (export / "clips" / f"{clip}.png").read_bytes()
        assert _request(server, "POST", "/api/answer", good)[0] == 200
        one = csv.read_bytes()
        assert len(_rows(csv)) == 1
        assert _request(server, "POST", "/api/answer", good)[0] == 409
        assert csv.read_bytes() == one


def _edit_manifest(folder: Path, edit) -> None:
    path = folder / "manifest.json"
    data = json.loads(path.read_text())
    edit(data)
    path.write_text(json.dumps(data))


def _bad_starts(tmp: Path, export: Path) -> dict:
    """name -> (args after ``prefs``, words of the one-line refusal)."""
    other = _synthetic_export(tmp / "other", seed=9, ids=load_manifest(export).clips)
    foreign = tmp / "foreign.csv"
    log = AnswerLog(foreign, load_manifest(other))
    log.record("anna", "p0000", "left")
    log.close()
    (tmp / "plain.csv").write_text("left,right,choice\na,b,left\n")
    (tmp / "torn.csv").write_text(",".join(COLUMNS) + "\np0000,x")
    traversal = tmp / "traversal"
    shutil.copytree(export, traversal)
    _edit_manifest(traversal, lambda d: d["clips"][0].update(file="../../secret.png"))
    tampered = tmp / "tampered"
    shutil.copytree(export, tampered)
    png = next((tampered / "clips").iterdir())
    png.write_bytes(png.read_bytes()[:-4])
    plain = synthetic_clips(4, 0).save(tmp / "plainset")
    (tmp / "adir").mkdir()
    e, csv = str(export), str(tmp / "new.csv")
    return {
        "any_address": ([e, "--out", csv, "--host", "0.0.0.0"],
                        ("--host", "loopback", "--allow-remote")),
        "lan_address": ([e, "--out", csv, "--host", "192.168.1.5"], ("--host", "--allow-remote")),
        "hostname": ([e, "--out", csv, "--host", "example.org"], ("--host", "--allow-remote")),
        "out_inside_clips": ([e, "--out", str(export / "p.csv")], ("--out", "inside the input")),
        "out_a_folder": ([e, "--out", str(tmp / "adir")], ("not a regular file",)),
        "out_missing_folder": ([e, "--out", str(tmp / "no" / "p.csv")],
                               ("folder does not exist",)),
        "plain_csv": ([e, "--out", str(tmp / "plain.csv")], ("not a CSV written by",)),
        "torn_csv": ([e, "--out", str(tmp / "torn.csv")], ("incomplete",)),
        "other_export_csv": ([e, "--out", str(foreign)], ("another clip set",)),
        "no_manifest": ([str(plain), "--out", csv], ("no manifest.json", "--export-clips")),
        "file_outside": ([str(traversal), "--out", csv], ("outside the clips folder",)),
        "tampered_png": ([str(tampered), "--out", csv], ("checksum",)),
        "bad_annotator": ([e, "--out", csv, "--annotator", "a b"], ("--annotator",)),
        "bad_port": ([e, "--out", csv, "--port", "70000"], ("--port",)),
    }  # fmt: skip


def test_bad_starts_are_refused_in_one_line_with_nothing_written(export, tmp_path, capsys):
    """Each bad start: exit 2, one line naming the option or file and the fix, no file
    created or changed anywhere (the CSV included)."""
    for name, (args, words) in _bad_starts(tmp_path, export).items():
        port = [] if "--port" in args else ["--port", "0"]
        before = tree_digest(tmp_path)
        code, _, err = run_cli(["prefs", *args, *port], capsys)
        assert code == 2, (name, err)
        lines = error_lines(err)
        assert len(lines) == 1 and all(w in lines[0] for w in words), (name, err)
        assert tree_digest(tmp_path) == before, name


def test_a_second_server_on_the_csv_or_port_is_refused_and_remote_needs_asking(export, tmp_path):
    from cogdata.errors import DatasetError

    csv = tmp_path / "prefs.csv"
    with serving(export, csv) as server:
        with pytest.raises(DatasetError, match="being written by another"):
            PrefsServer(export, csv, port=0)
        with pytest.raises(ValueError, match=f"--port {server.port}: cannot listen"):
            PrefsServer(export, tmp_path / "other.csv", port=server.port)
        assert not (tmp_path / "other.csv").exists()
    with pytest.raises(ValueError, match="--allow-remote"):
        PrefsServer(export, csv, host="0.0.0.0", port=0)
    remote = PrefsServer(export, csv, host="0.0.0.0", port=0, allow_remote=True)
    assert remote.httpd.server_address[0] == "0.0.0.0"
    remote.close()


def test_ctrl_c_ends_the_command_with_a_one_line_summary(export, tmp_path):
    """``cogreward prefs`` in a process: it prints its address, takes one answer, and SIGINT
    ends it with exit 0 and one line saying what it wrote."""
    csv = tmp_path / "prefs.csv"
    env = {**os.environ, "PYTHONPATH": str(Path(__file__).resolve().parents[1])}
    proc = subprocess.Popen(
        [sys.executable, "-m", "cogreward.cli", "prefs", str(export), "--out", str(csv),
         "--port", "0", "--annotator", "anna"],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
    )  # fmt: skip
    try:
        first = proc.stdout.readline()
        assert "open http://127.0.0.1:" in first, first + proc.stderr.read()
        port = int(first.split("open http://127.0.0.1:")[1].split("/")[0])

        class Server:
            pass

        server = Server()
        server.port = port
        body = {"annotator": "anna", "pair": "p0000", "choice": "right"}
        assert _request(server, "POST", "/api/answer", body)[0] == 200
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=20)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    last = out.strip().splitlines()
    assert len(last) == 1, out
    assert "wrote 1 answer(s)" in last[0] and str(csv) in last[0] and "anna: 1 of 8" in last[0]
    assert [r["choice"] for r in _rows(csv)] == ["right"]


# -- the CSV trains RLHF -------------------------------------------------------------------------


def _answer_all(folder: Path, csv: Path, annotators=("anna", "ben")) -> int:
    """Every pair answered by each annotator, as the annotator's rule (the safer clip)."""
    from rl_demo.algos.rlhf import ClipSet, safer

    clips, manifest = ClipSet.load(folder), load_manifest(folder)
    index = clips.index()
    left = np.array([index[p.left] for p in manifest.pairs])
    right = np.array([index[p.right] for p in manifest.pairs])
    truth = [c.replace("_", "-") for c in safer(clips, left, right, 0.5)]
    log = AnswerLog(csv, manifest)
    for who in annotators:
        for pair, choice in zip(manifest.pairs, truth, strict=True):
            log.record(who, pair.pair, choice)
    log.close()
    return len(annotators) * len(manifest.pairs)


def test_the_prefs_csv_trains_rlhf_and_a_csv_of_other_clips_is_refused(
    braking_export, tmp_path, capsys, monkeypatch
):
    """``bench-rl --rlhf-clips EXPORT --preferences CSV``: the RLHF run fits its model on the
    CSV's 20 answers (no rounds, no agent clips) and records the CSV with its checksum; refused
    before any run, one line naming the file: a CSV of another export whose clip ids are the
    same (other frames), a CSV without checksums, an export whose frames changed."""
    from cogdata import io as cio
    from rl_demo.algos.rlhf import ClipSet, PreferenceError, build_rlhf

    folder, code, _, err = braking_export
    assert code == 0, err
    monkeypatch.setitem(PRESETS, "tiny", TINY)
    csv = tmp_path / "prefs.csv"
    n = _answer_all(folder, csv)
    out = tmp_path / "bench"
    base = ["bench-rl", "--preset", "tiny", "--methods", "rlhf", "--scenarios", "braking", "-q"]
    code, _, err = run_cli([*base, "--out", out, "--rlhf-clips", folder, "--preferences", csv],
                           capsys)  # fmt: skip
    assert code == 0, err
    run = out / "runs" / "braking-rlhf-seed0"
    summary = json.loads((run / "summary.json").read_text())
    assert (summary["rlhf_preferences"], summary["rlhf_rounds"]) == (n, 0)
    assert summary["rlhf_agent_clips"] == 0
    config = json.loads((run / "config.json").read_text())
    assert config["rlhf_preferences"] == str(csv.absolute())
    assert config["rlhf_sha256"].endswith(":" + cio.sha256sum(csv))

    ids = list(load_manifest(folder).clips)
    other = _synthetic_export(tmp_path / "other", n=len(ids), seed=9, ids=ids)
    foreign = tmp_path / "foreign.csv"
    _answer_all(other, foreign, ("anna",))
    bare = tmp_path / "bare.csv"
    bare.write_text("left,right,choice\n" + "".join(
        f"{line.split(',')[1]},{line.split(',')[2]},left\n"
        for line in csv.read_text().splitlines()[1:]))  # fmt: skip
    changed = tmp_path / "changed"
    shutil.copytree(folder, changed)
    frames = np.load(changed / "frames.npy")
    frames[0, 0, 0, 0] ^= 1
    np.save(changed / "frames.npy", frames)
    refusals = {
        (str(folder), str(foreign)): (str(foreign), "line 2", "another checksum"),
        (str(folder), str(bare)): (str(bare), "no left_sha256", "cogreward prefs"),
        (str(changed), str(csv)): ("frames.npy", "not the clip exported"),
    }
    out2 = tmp_path / "bench2"
    for (clips_dir, prefs), words in refusals.items():
        code, _, err = run_cli([*base, "--out", out2, "--rlhf-clips", clips_dir,
                                "--preferences", prefs], capsys)  # fmt: skip
        lines = error_lines(err)
        assert code == 2 and len(lines) == 1 and all(w in lines[0] for w in words), err
        assert not out2.exists()
    from stable_baselines3.common.vec_env import DummyVecEnv

    from rl_demo.envs import EmergencyBrakingEnv

    venv = DummyVecEnv([lambda: EmergencyBrakingEnv(max_duration_s=5.0)])
    with pytest.raises(PreferenceError, match="another checksum"):
        build_rlhf(venv, {}, seed=0, clips=ClipSet.load(folder), preferences=foreign)
    venv.close()
