// Keep the page responsive while the embedded 3D view renders.
//
// The view (viser, /viz/...) is a same-origin iframe: it shares the page's main thread, and
// with software WebGL one frame can take longer than a click may wait. This module paces the
// view's frames by the main thread's lag, measured here: up to 30 frames/s while the lag is
// small, 5 frames/s when the page is busy, 2 when it is very busy, and none at all while the
// pointer rests on the safety bar, while a push is held on a busy page (the push is re-sent
// from this thread every 50 ms and must not starve) or while the page is hidden. Only the
// iframe's requestAnimationFrame is paced; its data keeps arriving, so the next frame is
// current.

const PERIODS = { idle: 1000 / 30, busy: 200, overloaded: 500 }; // [ms] between frames
const TICK = 100; // [ms] lag probe period
const BUSY_LAG = 40; // [ms] mean probe lateness above which the page counts as busy
const OVERLOADED_LAG = 150; // [ms]
const CALM_AFTER = 2000; // [ms] of low lag before the rate goes up again

/** Pace `iframe`'s rendering; returns {pause(on), hold(on), state(), stop()}. */
export function paceView(iframe) {
  const pace = { period: PERIODS.idle, paused: false, holding: false, lag: 0, calmSince: performance.now(), frames: 0, level: "idle" };
  const stopped = () => pace.paused || (pace.holding && pace.level !== "idle");
  let expected = performance.now() + TICK;
  const probe = setInterval(() => {
    const now = performance.now();
    pace.lag = 0.7 * pace.lag + 0.3 * Math.max(0, now - expected);
    expected = now + TICK;
    const level = pace.lag > OVERLOADED_LAG ? "overloaded" : pace.lag > BUSY_LAG ? "busy" : "idle";
    if (level !== "idle") pace.calmSince = now;
    if (level !== "idle" || now - pace.calmSince > CALM_AFTER) pace.level = level;
    pace.period = PERIODS[pace.level];
    iframe.dataset.renderLevel = stopped() ? "paused" : pace.level;
  }, TICK);
  const install = () => {
    try {
      patch(iframe.contentWindow, pace, stopped);
    } catch { /* cross-origin or gone: leave it alone */ }
  };
  iframe.addEventListener("load", install);
  install();
  return {
    pause(on) {
      pace.paused = Boolean(on);
      iframe.dataset.renderLevel = stopped() ? "paused" : pace.level;
    },
    hold(on) {
      pace.holding = Boolean(on);
      iframe.dataset.renderLevel = stopped() ? "paused" : pace.level;
    },
    state: () => ({ ...pace }),
    stop() { clearInterval(probe); },
  };
}

function patch(win, pace, stopped) {
  if (!win || win.__telerehabPaced) return;
  const raf = win.requestAnimationFrame.bind(win);
  let last = 0;
  const run = (cb) => raf((t) => {
    last = performance.now();
    pace.frames += 1;
    cb(t);
  });
  win.requestAnimationFrame = (cb) => {
    const off = stopped();
    const wait = off ? pace.period : last + pace.period - performance.now();
    if (wait <= 1 && !off) return run(cb);
    return win.setTimeout(() => win.requestAnimationFrame(cb), Math.max(wait, 16));
  };
  win.__telerehabPaced = true;
  win.__telerehabNativeRaf = raf; // for the e-stop benchmark's "unpaced" comparison
}
