// Live job updates for the dashboard: Server-Sent Events from /dashboard/events (server-rendered rows),
// falling back to polling /dashboard/api/jobs when the stream is unavailable; and the cancel button.
(function () {
  "use strict";
  const body = document.getElementById("jobs-body");
  const progressBox = document.getElementById("job-progress");
  const liveState = document.getElementById("live-state");
  const execBox = document.getElementById("executor-status");
  let lastMessage = 0;
  let pollTimer = null;

  function setState(text) { if (liveState) liveState.textContent = text; }

  function apply(payload) {
    lastMessage = Date.now();
    if (body && payload.rows_html !== undefined) body.innerHTML = payload.rows_html;
    if (execBox && payload.executor_html !== undefined) execBox.innerHTML = payload.executor_html;
    if (progressBox && payload.progress_html !== undefined) {
      progressBox.innerHTML = payload.progress_html;
      const job = (payload.jobs || [])[0];
      const status = document.getElementById("job-status");
      if (job && status) { status.textContent = job.status; status.className = "status status-" + job.status; }
      if (job && job.terminal && progressBox.dataset.terminal !== "1") { window.location.reload(); }
    }
  }

  function query() {
    const q = new URLSearchParams();
    if (progressBox) q.set("job", progressBox.dataset.jobId);
    return q.toString();
  }

  function poll() {
    fetch("/dashboard/api/jobs?html=1&" + query()).then(r => r.json()).then(p => { apply(p); setState("live (polling)"); })
      .catch(() => setState("offline — retrying"));
  }

  function startPolling() { if (!pollTimer) { pollTimer = setInterval(poll, 2000); poll(); } }

  function start() {
    if (!body && !(progressBox && progressBox.dataset.terminal === "0")) return;
    if (!window.EventSource) { startPolling(); return; }
    const es = new EventSource("/dashboard/events?" + query());
    es.onmessage = (ev) => { apply(JSON.parse(ev.data)); setState("live (server-sent events)"); };
    es.addEventListener("ping", () => { lastMessage = Date.now(); setState("live (server-sent events)"); });
    es.onerror = () => { setState("reconnecting…"); };
    // If the stream stays silent (a proxy buffering it, say), poll instead.
    setInterval(() => { if (Date.now() - lastMessage > 15000) startPolling(); }, 5000);
  }

  document.addEventListener("click", (ev) => {
    const btn = ev.target.closest("button.cancel");
    if (!btn) return;
    btn.disabled = true;
    btn.textContent = "canceling…";
    const id = encodeURIComponent(btn.dataset.jobId);
    // "api": the open API's DELETE; "dashboard": the cookie-authenticated route (the API has keys).
    const req = btn.dataset.mode === "dashboard"
      ? fetch("/dashboard/jobs/" + id + "/cancel", { method: "POST", headers: { "X-Graspset-Dashboard": "1" } })
      : fetch("/v1/jobs/" + id, { method: "DELETE" });
    req.then((r) => {
      if (!r.ok) { btn.textContent = "cancel failed (" + r.status + ")"; btn.disabled = false; }
    }).catch(() => { btn.textContent = "cancel failed"; btn.disabled = false; });
  });

  // A finished job whose pictures the worker is still rendering: reload once the first thumbnail exists.
  const pending = document.querySelector("#no-3d[data-pending='1']");
  if (pending) {
    let tries = 0;
    const probe = setInterval(() => {
      tries += 1;
      if (tries > 100) { clearInterval(probe); return; }
      fetch(pending.dataset.probe, { cache: "no-store" }).then((r) => {
        if (r.ok) { clearInterval(probe); window.location.reload(); }
      }).catch(() => {});
    }, 3000);
  }

  start();
})();
