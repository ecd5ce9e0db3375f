// The avatar page's microphone as 16 kHz mono: an AudioWorklet processor (it runs on the audio
// thread) that averages the context's channels into one, brings it to 16000 samples a second (the
// mean of the samples each output sample spans; the browser has resampled already when the context
// runs at 16 kHz) and posts 16-bit chunks of 0.1 s to the page, which sends them on (avatar.js).
"use strict";
const RATE = 16000;
const CHUNK = 1600;

class ManamiMicrophone extends AudioWorkletProcessor {
  constructor() {
    super();
    this.chunk = new Int16Array(CHUNK);
    this.filled = 0;
    this.sum = 0; this.count = 0; this.last = 0;
    this.owed = 0;  // output samples owed, in units of 1/sampleRate (whole numbers: no drift)
  }

  process(inputs) {
    const channels = inputs[0];
    if (!channels || channels.length === 0) return true;
    const length = channels[0].length;
    for (let i = 0; i < length; i++) {
      let value = 0;
      for (const channel of channels) value += channel[i];
      this.sum += value / channels.length; this.count += 1;
      this.owed += RATE;
      while (this.owed >= sampleRate) {
        this.owed -= sampleRate;
        if (this.count) { this.last = this.sum / this.count; this.sum = 0; this.count = 0; }
        this.chunk[this.filled++] = Math.max(-32768, Math.min(32767, Math.round(this.last * 32768)));
        if (this.filled === CHUNK) {
          this.port.postMessage(this.chunk.buffer, [this.chunk.buffer]);
          this.chunk = new Int16Array(CHUNK);
          this.filled = 0;
        }
      }
    }
    return true;
  }
}

registerProcessor("manami-microphone", ManamiMicrophone);
