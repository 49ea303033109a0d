// The screen's arrangement: one screen with the plots in front, a drawer of tabs for the
// rest, and presentation mode for a projector.
//
// Panels register here: registerView("stage", …) adds a tab to the right-hand plot slot
// (the recorder today; the patch board and the machine later), registerView("drawer", …)
// a tab to the side drawer.  Anything that draws listens to the bus's "layout" event.

import { $, el, emit, st } from "./state.js";

export const plotConfig = { displaylogo: false, responsive: true,
                            modeBarButtonsToRemove: ["lasso2d", "select2d", "autoScale2d"] };

/** Sizes for plots: larger everything in presentation mode. */
export function plotStyle() {
  if (st.present) {
    const big = window.innerWidth >= 1700;
    return { font: big ? 24 : 18, line: 4, marker: 11, marginL: big ? 110 : 90, marginB: big ? 80 : 66, ticks: 4 };
  }
  return { font: 13, line: 2, marker: 7, marginL: 70, marginB: 50, ticks: 5 };
}

const views = { stage: new Map(), drawer: new Map() };

/** Add a tab to a slot: `stage` (beside the plotter) or `drawer` (the side drawer). */
export function registerView(slot, { id, title, element, help = "" }) {
  const tabs = $(`#${slot}-tabs`);
  const body = $(`#${slot}-views`);
  const tab = el("button", { type: "button", role: "tab", id: `tab-${id}`, className: "tab",
                             title: help }, title);
  tab.setAttribute("aria-controls", `view-${id}`);
  tab.addEventListener("click", () => showView(slot, id));
  tabs.append(tab);
  if (!element.parentElement) body.append(element);
  element.id = element.id || `view-${id}`;
  element.setAttribute("role", "tabpanel");
  views[slot].set(id, { tab, element });
  if (views[slot].size === 1) showView(slot, id);
  else element.hidden = true;
}

export function showView(slot, id) {
  for (const [vid, v] of views[slot]) {
    const on = vid === id;
    v.element.hidden = !on;
    v.tab.classList.toggle("active", on);
    v.tab.setAttribute("aria-selected", String(on));
  }
  if (slot === "drawer") $("#drawer").dataset.view = id;
  relayout();
}

export function setDrawer(open) {
  document.body.classList.toggle("drawer-closed", !open);
  const b = $("#drawer-toggle");
  b.setAttribute("aria-expanded", String(open));
  b.textContent = open ? "hide panels ▸" : "◂ panels";
  relayout();
}

export function setPresent(on) {
  st.present = on;
  document.body.classList.toggle("present", on);
  const b = $("#present");
  b.setAttribute("aria-pressed", String(on));
  b.textContent = on ? "leave presentation" : "presentation";
  // on a laptop's screen the plots need the drawer's width in presentation mode
  if (on && window.innerWidth < 1700) setDrawer(false);
  else if (!on) setDrawer(true);
  else relayout();
}

let pending = 0;
export function relayout() {
  cancelAnimationFrame(pending);
  pending = requestAnimationFrame(() => {
    for (const id of ["xy", "recorder"]) {
      const gd = document.getElementById(id);
      if (gd && gd.data && gd.offsetParent) Plotly.Plots.resize(gd);
    }
    emit("layout", {});
  });
}

export function initLayout() {
  $("#present").addEventListener("click", () => setPresent(!st.present));
  $("#drawer-toggle").addEventListener("click",
    () => setDrawer(document.body.classList.contains("drawer-closed")));
  window.addEventListener("resize", relayout);
  // a plot follows its box whenever the box changes (a note appears, the drawer closes)
  const seen = new WeakMap();
  const ro = new ResizeObserver((entries) => {
    for (const e of entries) {
      const key = `${Math.round(e.contentRect.width)}x${Math.round(e.contentRect.height)}`;
      if (seen.get(e.target) === key) continue;
      seen.set(e.target, key);
      st.resizes = (st.resizes ?? 0) + 1;
      if (e.target.data) Plotly.Plots.resize(e.target);
    }
  });
  for (const id of ["xy", "recorder"]) ro.observe(document.getElementById(id));
  if (new URLSearchParams(location.search).get("present") === "1") setPresent(true);
}
