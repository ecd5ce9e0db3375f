// The avatar page: draws manami, performs the cues the web service sends (arm poses, a voice line),
// and streams the camera (JPEG frames) and the microphone (16 kHz PCM, 0.1 s a message) back to it.
"use strict";
// the page's own token, from its address (/?token=...): the socket and the page's settings need it
const token = new URLSearchParams(location.search).get("token") || "";
const statusLine = document.getElementById("status");
const bubble = document.getElementById("bubble");
const canvas = document.getElementById("avatar");
const video = document.getElementById("video");
const draw2d = canvas.getContext("2d");
const manami = { left: 0, right: 0, mouth: 0, blink: 0, cue: null };
const page = { socket: null, settings: null, stream: null, sent: 0, audio: null, sound: 0, soundSent: 0 };
window.manamiPage = page; // for tests and the curious

function say(text) { statusLine.textContent = text; }

// --- what is in use: the camera and the microphone, shown while their tracks are live ----------
function inUse(kind) {
  const tracks = page.stream ? page.stream.getTracks().filter((t) => t.kind === kind) : [];
  return tracks.some((t) => t.readyState === "live" && t.enabled);
}

function showInUse() {
  for (const [id, kind, name] of [["camera-in-use", "video", "camera"], ["mic-in-use", "audio", "microphone"]]) {
    const on = inUse(kind);
    const shown = document.getElementById(id);
    shown.dataset.on = String(on);
    shown.textContent = name + (on ? " on" : " off");
  }
}
setInterval(showInUse, 1000);  // a track the browser ends (a device unplugged, permission taken back)

// --- drawing -------------------------------------------------------------------------------
function arm(x, y, degrees, side) {
  // degrees raised from hanging down: 0 at the side, 90 out, 180 straight up
  const a = (degrees * Math.PI) / 180;
  const dx = side * Math.sin(a) * 95, dy = Math.cos(a) * 95;
  draw2d.strokeStyle = "#e8a87c"; draw2d.lineWidth = 22; draw2d.lineCap = "round";
  draw2d.beginPath(); draw2d.moveTo(x, y); draw2d.lineTo(x + dx, y + dy); draw2d.stroke();
  draw2d.fillStyle = "#f6c6a0"; draw2d.beginPath(); draw2d.arc(x + dx, y + dy, 15, 0, 2 * Math.PI); draw2d.fill();
}

function render(now) {
  const w = canvas.width, h = canvas.height;
  draw2d.clearRect(0, 0, w, h);
  const cx = w / 2, body = 250;
  draw2d.fillStyle = "#f7b267"; draw2d.beginPath(); draw2d.ellipse(cx, body + 40, 95, 110, 0, 0, 2 * Math.PI); draw2d.fill();
  arm(cx - 88, body - 5, manami.left, -1);
  arm(cx + 88, body - 5, manami.right, 1);
  draw2d.fillStyle = "#fde2c4"; draw2d.beginPath(); draw2d.arc(cx, 130, 90, 0, 2 * Math.PI); draw2d.fill();
  draw2d.fillStyle = "#f4845f"; // ears
  for (const side of [-1, 1]) { draw2d.beginPath(); draw2d.arc(cx + side * 70, 55, 26, 0, 2 * Math.PI); draw2d.fill(); }
  draw2d.fillStyle = "#fde2c4"; draw2d.beginPath(); draw2d.arc(cx, 130, 86, 0, 2 * Math.PI); draw2d.fill();
  const blink = Math.sin(now / 900) > 0.985 ? 2 : 11;
  draw2d.fillStyle = "#333";
  for (const side of [-1, 1]) { draw2d.beginPath(); draw2d.ellipse(cx + side * 32, 115, 9, blink, 0, 0, 2 * Math.PI); draw2d.fill(); }
  draw2d.fillStyle = "#f28ca0";
  for (const side of [-1, 1]) { draw2d.beginPath(); draw2d.arc(cx + side * 55, 150, 12, 0, 2 * Math.PI); draw2d.fill(); }
  draw2d.strokeStyle = "#a33"; draw2d.lineWidth = 5; draw2d.beginPath();
  const open = manami.mouth ? 8 + 6 * Math.abs(Math.sin(now / 90)) : 0;
  draw2d.ellipse(cx, 165, 24, 6 + open, 0, 0, Math.PI); draw2d.stroke();
  requestAnimationFrame(render);
}
requestAnimationFrame(render);

// --- cues ----------------------------------------------------------------------------------
function report(cue, ok, error) {
  send(JSON.stringify({ type: "done", cue: cue.cue, part: cue.part, ok: ok, error: error || "" }));
}

function tween(from, to, seconds) {
  return new Promise((resolve) => {
    const start = performance.now();
    function stepTo(now) {
      const t = seconds > 0 ? Math.min(1, (now - start) / (seconds * 1000)) : 1;
      manami.left = from[0] + (to[0] - from[0]) * t;
      manami.right = from[1] + (to[1] - from[1]) * t;
      if (t < 1) setTimeout(() => stepTo(performance.now()), 16); else resolve();
    }
    stepTo(start);
  });
}

async function performMotion(cue) {
  for (const [left, right, beats] of cue.poses) {
    await tween([manami.left, manami.right], [left, right], beats * cue.beat_seconds);
  }
  if (cue.poses.length > 1 || cue.beat_seconds > 0) report(cue, true);
}

function speakWords(cue, finish) {
  const synth = window.speechSynthesis;
  const estimate = Math.max(1.5, cue.words.split(/\s+/).length * 0.4);
  const fallback = setTimeout(finish, estimate * 1000 + 500);  // a synthesis that never ends
  if (!synth || !window.SpeechSynthesisUtterance || synth.getVoices().length === 0) return;
  const utterance = new SpeechSynthesisUtterance(cue.words);
  utterance.onend = () => { clearTimeout(fallback); finish(); };
  utterance.onerror = () => {};
  synth.speak(utterance);
}

function performVoice(cue) {
  bubble.textContent = cue.words;
  manami.mouth = 1;
  let finished = false;
  const finish = () => {
    if (finished) return;
    finished = true; manami.mouth = 0; bubble.textContent = ""; report(cue, true);
  };
  if (!cue.voice) { speakWords(cue, finish); return; }
  const sound = new Audio("/voices/" + encodeURIComponent(cue.voice));
  let guard = null;
  sound.onloadedmetadata = () => { guard = setTimeout(finish, (sound.duration + 1.5) * 1000); };
  sound.onended = () => { clearTimeout(guard); finish(); };
  sound.onerror = () => speakWords(cue, finish);
  sound.play().catch(() => speakWords(cue, finish));
}

function onCue(cue) {
  if (cue.part === "motion") performMotion(cue);
  else if (cue.part === "voice") performVoice(cue);
}

// --- the link to the web service -----------------------------------------------------------
function send(data) {
  if (page.socket && page.socket.readyState === WebSocket.OPEN) page.socket.send(data);
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss://" : "ws://";
  const socket = new WebSocket(`${scheme}${location.host}/ws/avatar?token=${encodeURIComponent(token)}`);
  socket.binaryType = "arraybuffer";
  socket.onopen = () => {
    page.socket = socket;
    say(page.settings.camera === false ? "connected: manami can hear you (no camera)" : "connected: manami can see and hear you");
  };
  socket.onmessage = (event) => { try { onCue(JSON.parse(event.data)); } catch (e) { console.warn(e); } };
  socket.onclose = () => { page.socket = null; say("disconnected; trying again…"); setTimeout(connect, 1000); };
}

// --- camera and microphone -----------------------------------------------------------------
function sendFrames() {
  const s = page.settings;
  const frame = document.createElement("canvas");
  frame.width = s.width; frame.height = s.height;
  const context = frame.getContext("2d");
  setInterval(() => {
    if (!page.socket || video.readyState < 2 || page.socket.bufferedAmount > 256 * 1024) return;
    context.drawImage(video, 0, 0, s.width, s.height);
    const taken = Date.now();
    frame.toBlob(async (blob) => {
      if (!blob) return;
      const jpeg = new Uint8Array(await blob.arrayBuffer());
      const message = new Uint8Array(8 + jpeg.length);
      new DataView(message.buffer).setFloat64(0, taken, true);
      message.set(jpeg, 8);
      send(message.buffer);
      page.sent += 1;
    }, "image/jpeg", s.quality);
  }, 1000 / s.fps);
}

async function soundContext() {
  // 16 kHz from the browser's own resampler where it can; else the context's rate, brought down by the worklet
  let wanted = null;
  try {
    wanted = new AudioContext({ sampleRate: 16000 });
    return [wanted, wanted.createMediaStreamSource(page.stream)];
  } catch (error) {  // a browser that cannot resample a microphone into such a context
    if (wanted) wanted.close();
    const context = new AudioContext();
    return [context, context.createMediaStreamSource(page.stream)];
  }
}

async function sendSound() {
  const [context, source] = await soundContext();
  page.audio = context;
  await context.audioWorklet.addModule("/static/microphone.js");
  const microphone = new AudioWorkletNode(context, "manami-microphone");
  microphone.port.onmessage = (event) => {
    const pcm = new Uint8Array(event.data);
    const start = page.sound;  // its first sample's index in this stream: a chunk not sent leaves a gap
    page.sound += pcm.length / 2;
    if (!page.socket || page.socket.bufferedAmount > 256 * 1024) return;  // a slow link loses sound, never queues it
    const message = new Uint8Array(20 + pcm.length);
    const header = new DataView(message.buffer);
    header.setFloat64(0, Date.now(), true);
    message.set([80, 67, 77, 49], 8);  // "PCM1"
    header.setBigUint64(12, BigInt(start), true);
    message.set(pcm, 20);
    send(message.buffer);
    page.soundSent += 1;
  };
  const silent = context.createGain(); silent.gain.value = 0;
  source.connect(microphone); microphone.connect(silent); silent.connect(context.destination);
  return context;
}

async function begin() {
  page.settings = await (await fetch(`/page.json?token=${encodeURIComponent(token)}`)).json();
  const camera = page.settings.camera !== false;  // false: no consent to the camera, only the microphone
  try {
    page.stream = await navigator.mediaDevices.getUserMedia({
      video: camera ? { width: 640, height: 480 } : false,
      audio: { echoCancellation: true, noiseSuppression: false },
    });
  } catch (error) {
    say("manami needs " + (camera ? "the camera and the microphone: " : "the microphone: ") + error.message
      + " (allow them and reload)");
    return;
  }
  for (const track of page.stream.getTracks()) track.addEventListener("ended", showInUse);
  showInUse();
  video.srcObject = page.stream;
  const context = await sendSound();
  const go = () => { connect(); if (camera) sendFrames(); };
  if (context.state === "suspended") {  // browsers start sound only after a click
    const start = document.getElementById("start");
    start.hidden = false;
    say("press Start");
    start.onclick = async () => { await context.resume(); start.hidden = true; go(); };
  } else {
    go();
  }
}
begin();
