// Line-oriented front end to the npm package pbasic-tokenizer (Parallax's tokenizer 1.30 built
// with emscripten), used only by tools/difffuzz.py as a differential oracle; not a CI dependency.
//
// stdin: one JSON string per line (the PBASIC source, one character per byte, latin-1).
// stdout: one JSON object per line with the raw TModuleRec fields difffuzz.py compares.
// The package's own compile() decodes the error text as UTF-8 and never frees the source buffer,
// so this script calls the exported C function itself and reads the record's bytes directly.
'use strict';
const fs = require('fs');
const path = require('path');
const readline = require('readline');

const dir = process.argv[2];
const file = require.resolve('pbasic-tokenizer', { paths: [dir] });
// Expose the emscripten Module next to the package's exports (read-only use of its heap).
const text = fs.readFileSync(file, 'utf8').replace(
  'module.exports = {\n\t  version: version,', 'module.exports = {\n\t  Module: Module, version: version,');
const m = { exports: {} };
new Function('module', 'exports', 'require', '__dirname', text)(m, m.exports, require, path.dirname(file));
const Mod = m.exports.Module;
if (!Mod) { throw new Error('pbasic-tokenizer: could not reach its Module object'); }

const REC = 6508; // sizeof(TModuleRec) in the package's C build
const u32 = (h, p) => (h[p] | (h[p + 1] << 8) | (h[p + 2] << 16) | (h[p + 3] << 24)) >>> 0;
const hex = (a) => Buffer.from(a).toString('hex');
const cstr = (h, p) => { let s = ''; while (p && h[p]) { s += String.fromCharCode(h[p]); p++; } return s; };

function compile(source) {
  const n = source.length;
  const src = Mod._malloc(n + 1);
  for (let i = 0; i < n; i++) { Mod.HEAPU8[src + i] = source.charCodeAt(i) & 0xff; }
  Mod.HEAPU8[src + n] = 0;
  const rec = Mod._malloc(REC);
  Mod.HEAPU8.fill(0, rec, rec + REC);
  const h0 = Mod.HEAPU8;
  h0[rec + 88] = n & 0xff; h0[rec + 89] = (n >> 8) & 0xff; h0[rec + 90] = (n >> 16) & 0xff; h0[rec + 91] = (n >>> 24) & 0xff;
  Mod.ccall('Compile', 'number', ['number', 'number', 'number', 'number', 'number'], [rec, src, 0, 1, 0]);
  const h = Mod.HEAPU8;
  const r = rec;
  const out = {
    ok: h[r] === 1,
    error: cstr(h, u32(h, r + 4)),
    debug: h[r + 8] === 1,
    module: h[r + 9],
    language: u32(h, r + 80),
    start: u32(h, r + 92),
    length: u32(h, r + 96),
    eeprom: hex(h.subarray(r + 100, r + 2148)),
    flags: hex(h.subarray(r + 2148, r + 4196)),
    var_counts: [h[r + 4196], h[r + 4197], h[r + 4198], h[r + 4199]],
    packets: h[r + 4200],
  };
  out.packet_bytes = hex(h.subarray(r + 4201, r + 4201 + 18 * out.packets));
  Mod._free(rec);
  Mod._free(src);
  return out;
}

const rl = readline.createInterface({ input: process.stdin, terminal: false });
rl.on('line', (line) => {
  let out;
  try { out = compile(JSON.parse(line)); } catch (e) { out = { crash: String(e) }; }
  process.stdout.write(JSON.stringify(out) + '\n');
});
