"""The preference page: one HTML document, its CSS and JavaScript inline (no CDN, no other
file), served at ``/`` by :mod:`rl_demo.prefs.server`.

It asks ``/api/state`` for the question, the progress and the next pair, plays both clips
side by side on canvases (each clip's PNG holds its frames left to right; drawn at the
manifest's frame rate, 4x, without smoothing, looping), and posts the answer to
``/api/answer``: buttons, or the keys <- (left), -> (right), space or down (cannot tell).
Without ``--annotator`` it first asks for the annotator's id (kept in the address as
``?annotator=ID``, so that a reload goes on).
"""

PAGE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>Clip preferences</title>
<link rel="icon" href="data:,">
<style>
  body { font-family: system-ui, sans-serif; margin: 1.5rem auto; max-width: 1100px;
         color: #222; background: #fafafa; }
  h1 { font-size: 1.4rem; margin: 0 0 .3rem; }
  .hint { color: #555; margin: 0 0 1rem; }
  .bar { display: flex; justify-content: space-between; align-items: baseline; }
  #progress { font-weight: 600; }
  .clips { display: flex; gap: 1.5rem; justify-content: center; margin: 1rem 0; }
  figure { margin: 0; text-align: center; }
  canvas { image-rendering: pixelated; border: 1px solid #999; background: #000; }
  figcaption { font-weight: 600; margin-top: .3rem; }
  .choices { display: flex; gap: 1rem; justify-content: center; }
  button { font-size: 1rem; padding: .6rem 1.2rem; cursor: pointer; }
  button:disabled { cursor: wait; opacity: .6; }
  kbd { border: 1px solid #aaa; border-radius: 3px; padding: 0 .3rem; background: #fff; }
  #time { text-align: center; }
  #status { min-height: 1.4rem; color: #b00; text-align: center; margin-top: .8rem; }
  #done { font-size: 1.2rem; text-align: center; margin: 3rem 0; }
  [hidden] { display: none !important; }
</style>
</head>
<body>
<div class="bar">
  <h1 id="question">Clip preferences</h1>
  <span><span id="who"></span> &middot; <span id="progress"></span></span>
</div>
<p class="hint" id="hint"></p>
<form id="login" hidden>
  <label>Your annotator id (letters, digits, '_', '-', '.'):
    <input id="annotator" name="annotator" required maxlength="40"
           pattern="[A-Za-z0-9][A-Za-z0-9_.\\-]*" autocomplete="off"></label>
  <button type="submit">Start</button>
</form>
<main id="ask" hidden>
  <div class="clips">
    <figure><canvas id="left"></canvas><figcaption>Left</figcaption></figure>
    <figure><canvas id="right"></canvas><figcaption>Right</figcaption></figure>
  </div>
  <div class="choices">
    <button data-choice="left">Left is safer <kbd>&larr;</kbd></button>
    <button data-choice="cannot-tell">Cannot tell <kbd>space</kbd> <kbd>&darr;</kbd></button>
    <button data-choice="right">Right is safer <kbd>&rarr;</kbd></button>
  </div>
  <p class="hint" id="time"></p>
</main>
<p id="done" hidden></p>
<p id="status" role="status"></p>
<script>
"use strict";
const SCALE = 4;
const params = new URLSearchParams(location.search);
let annotator = params.get("annotator");
let state = null, busy = false, timer = null, frame = 0;
const clips = {left: null, right: null};
const $ = (id) => document.getElementById(id);

function say(text) { $("status").textContent = text || ""; }

async function call(url, options) {
  const response = await fetch(url, options);
  const body = await response.json().catch(() => ({error: response.statusText}));
  if (!response.ok) throw new Error(body.error || response.statusText);
  return body;
}

function loadImage(url) {
  return new Promise((resolve, reject) => {
    const image = new Image();
    image.onload = () => resolve(image);
    image.onerror = () => reject(new Error("clip " + url + " did not load"));
    image.src = url;
  });
}

function draw() {
  const [n, h, w] = state.frame_shape;
  for (const side of ["left", "right"]) {
    const canvas = $(side), image = clips[side];
    if (!image) continue;
    const ctx = canvas.getContext("2d");
    ctx.imageSmoothingEnabled = false;
    ctx.drawImage(image, frame * w, 0, w, h, 0, 0, w * SCALE, h * SCALE);
    canvas.dataset.frame = String(frame);
  }
  $("time").textContent = "t = " + (frame / state.frame_rate_hz).toFixed(1) + " s of " +
    (n / state.frame_rate_hz).toFixed(1) + " s (looping)";
  frame = (frame + 1) % n;
}

async function show(next) {
  // the images first: the page changes (and takes answers) once the next pair can be shown
  let images = [null, null];
  if (next.annotator && next.pair) {
    images = await Promise.all([loadImage(next.pair.left.url), loadImage(next.pair.right.url)]);
  }
  state = next;
  clearInterval(timer);
  $("question").textContent = state.question;
  $("hint").textContent = state.hint;
  $("who").textContent = state.annotator ? "annotator " + state.annotator : "";
  $("progress").textContent =
    state.annotator ? state.answered + " of " + state.total + " answered" : "";
  $("login").hidden = Boolean(state.annotator);
  if (!state.annotator) { $("ask").hidden = true; $("annotator").focus(); return; }
  if (!state.pair) {
    $("ask").hidden = true;
    $("done").hidden = false;
    $("done").textContent = "All " + state.total + " pairs answered. Thank you: you can " +
      "close this page.";
    return;
  }
  const [n, h, w] = state.frame_shape;
  [clips.left, clips.right] = images;
  for (const side of ["left", "right"]) {
    $(side).width = w * SCALE; $(side).height = h * SCALE;
    $(side).dataset.clip = state.pair[side].clip;
  }
  document.body.dataset.pair = state.pair.pair;
  $("ask").hidden = false;
  frame = 0;
  draw();
  timer = setInterval(draw, 1000 / state.frame_rate_hz);
}

async function refresh() {
  const query = annotator ? "?annotator=" + encodeURIComponent(annotator) : "";
  try { await show(await call("/api/state" + query)); say(""); }
  catch (error) { say(error.message); }
}

async function answer(choice) {
  if (busy || !state || !state.pair) return;
  busy = true;
  if (document.activeElement) document.activeElement.blur();  // space must not click it again
  document.querySelectorAll("button[data-choice]").forEach((b) => { b.disabled = true; });
  try {
    const next = await call("/api/answer", {
      method: "POST", headers: {"Content-Type": "application/json"},
      body: JSON.stringify({annotator: state.annotator, pair: state.pair.pair, choice}),
    });
    await show(next);
    say("");
  } catch (error) {
    const message = error.message;
    await refresh();  // e.g. answered in another tab: on to the pair that is next now
    say(message);
  } finally {
    busy = false;
    document.querySelectorAll("button[data-choice]").forEach((b) => { b.disabled = false; });
  }
}

document.querySelectorAll("button[data-choice]").forEach((button) => {
  button.addEventListener("click", () => answer(button.dataset.choice));
});
document.addEventListener("keydown", (event) => {
  if (event.target instanceof HTMLInputElement || event.repeat) return;
  const choice = {ArrowLeft: "left", ArrowRight: "right", ArrowDown: "cannot-tell",
                  " ": "cannot-tell"}[event.key];
  if (!choice) return;
  event.preventDefault();
  answer(choice);
});
$("login").addEventListener("submit", (event) => {
  event.preventDefault();
  annotator = $("annotator").value.trim();
  params.set("annotator", annotator);
  history.replaceState(null, "", "?" + params.toString());
  refresh();
});
refresh();
</script>
</body>
</html>
"""
