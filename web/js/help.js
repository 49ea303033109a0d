// One-line help for whatever is under the pointer, focused, or tapped, in the hint bar at
// the foot of the screen: every control's title says what it does, so a touch screen,
// which shows no tooltips, still gets the words.

import { $ } from "./state.js";

export function initHelp() {
  const bar = $("#hint");
  const idle = bar.textContent;
  const show = (ev) => {
    const t = ev.target.closest?.("[title]");
    bar.textContent = t ? t.title : idle;
  };
  document.addEventListener("pointerover", show);
  document.addEventListener("focusin", show);
  document.addEventListener("pointerdown", show);
}
