// The state of Rerun's web viewer (rerun-sdk 0.47, `rerun --serve-web`): its index.html sets `window._handle`, whose
// viewer_state() returns a `rerun.viewer_control.v1alpha1.GetStateResponse`; decoded here without a protobuf library
// (field numbers from the descriptor rerun_bindings ships).
// Field numbers come from the FileDescriptorProto embedded in rerun_bindings.abi3.so (0.47.0).

function varint(buf, i) {
  let r = 0n, s = 0n;
  for (;;) {
    const c = buf[i++];
    r |= BigInt(c & 0x7f) << s;
    s += 7n;
    if (c < 0x80) return [r, i];
  }
}

function* fields(buf) {
  let i = 0;
  while (i < buf.length) {
    const [tag, j] = varint(buf, i);
    i = j;
    const fn = Number(tag >> 3n), wt = Number(tag & 7n);
    if (wt === 0) { const [v, k] = varint(buf, i); i = k; yield [fn, v]; }
    else if (wt === 2) { const [l, k] = varint(buf, i); const e = k + Number(l); yield [fn, buf.subarray(k, e)]; i = e; }
    else if (wt === 1) { yield [fn, buf.subarray(i, i + 8)]; i += 8; }
    else if (wt === 5) { yield [fn, buf.subarray(i, i + 4)]; i += 4; }
    else throw new Error(`unsupported wire type ${wt}`);
  }
}

const td = new TextDecoder();
const str = (b) => td.decode(b);
const i64 = (v) => BigInt.asIntN(64, v);

function decodeTimeline(b) {
  const t = { name: "", time_type: 0, start: null, end: null };
  for (const [fn, v] of fields(b)) {
    if (fn === 1) for (const [f2, v2] of fields(v)) { if (f2 === 1) t.name = str(v2); }
    else if (fn === 2) t.time_type = Number(v);
    else if (fn === 3) for (const [f2, v2] of fields(v)) { if (f2 === 1) t.start = i64(v2); else if (f2 === 2) t.end = i64(v2); }
  }
  return t;
}

function decodeRecording(b) {
  const r = { store_id: "", timelines: [], location: "" };
  for (const [fn, v] of fields(b)) {
    if (fn === 1) r.store_id = str(v);
    else if (fn === 2) r.timelines.push(decodeTimeline(v));
    else if (fn === 4) r.location = str(v);
  }
  return r;
}

function decodeView(b) {
  const w = { view_id: "", class: "", name: "", origin: "", visible: false, reports: [] };
  for (const [fn, v] of fields(b)) {
    if (fn === 1) w.view_id = str(v);
    else if (fn === 2) w.class = str(v);
    else if (fn === 3) w.name = str(v);
    else if (fn === 4) w.origin = str(v);
    else if (fn === 5) w.visible = v !== 0n;
    else if (fn === 6) {
      const rep = { severity: "", summary: "", details: null };
      for (const [f2, v2] of fields(v)) {
        if (f2 === 1) rep.severity = str(v2); else if (f2 === 2) rep.summary = str(v2); else if (f2 === 3) rep.details = str(v2);
      }
      w.reports.push(rep);
    }
  }
  return w;
}

/** Decode `GetStateResponse` bytes (Uint8Array). */
export function decodeViewerState(bytes) {
  const s = { location: "", active_store_id: "", recordings: [], views: [], viewer_version: "", loading: [] };
  for (const [fn, v] of fields(bytes)) {
    if (fn === 1) s.location = str(v);
    else if (fn === 2) s.active_store_id = str(v);
    else if (fn === 3) s.recordings.push(decodeRecording(v));
    else if (fn === 5) s.views.push(decodeView(v));
    else if (fn === 6) s.viewer_version = str(v);
    else if (fn === 7) {
      const l = { name: "", status: "" };
      for (const [f2, v2] of fields(v)) { if (f2 === 1) l.name = str(v2); else if (f2 === 2) l.status = str(v2); }
      s.loading.push(l);
    }
  }
  return s;
}

/**
 * Puppeteer wait: resolves with the decoded state once the viewer has an active recording whose
 * timelines all have data, nothing is loading, (optionally) views exist, and the
 * timeline ranges / view list have been unchanged for `stablePolls` consecutive polls.
 */
export async function waitForRerunReady(page, { timeoutMs = 120000, pollMs = 500, stablePolls = 3, needViews = true } = {}) {
  const t0 = Date.now();
  let last = null, same = 0;
  while (Date.now() - t0 < timeoutMs) {
    const raw = await page.evaluate(() => {
      const h = window._handle;
      if (!h) return null;
      if (h.has_panicked()) return { panic: h.panic_message() ?? "panic" };
      return Array.from(h.viewer_state());
    });
    if (raw && raw.panic) throw new Error(`rerun viewer panicked: ${raw.panic}`);
    if (raw) {
      const s = decodeViewerState(Uint8Array.from(raw));
      const rec = s.recordings.find((r) => r.store_id === s.active_store_id);
      const ok = rec && rec.timelines.length > 0 && rec.timelines.every((t) => t.end !== null)
        && s.loading.length === 0 && (!needViews || s.views.length > 0);
      const sig = JSON.stringify([rec?.timelines, s.views.map((v) => [v.view_id, v.reports.length])], (_, v) => typeof v === "bigint" ? v.toString() : v);
      if (ok && sig === last) { if (++same >= stablePolls) return s; } else same = 0;
      last = sig;
    }
    await new Promise((r) => setTimeout(r, pollMs));
  }
  throw new Error("timed out waiting for the Rerun viewer to load the recording");
}
