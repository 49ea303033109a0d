// The patch library: the list in the header, and what to do with a name that is not in it.

import { $, el, st } from "./state.js";

/** How a patch is named to a class: "Fig. 9, 10: Isentropic process …" or "Fix 1: …". */
export function patchName(p) {
  const fig = p.figure && /^\d/.test(p.figure) ? `Fig. ${p.figure}: ` : "";
  return `${fig}${p.title}`;
}

export async function loadPatches(select) {
  const patches = await (await fetch("/api/patches")).json();
  st.patches = patches;
  const groups = new Map();
  for (const p of patches) {
    if (!groups.has(p.group)) groups.set(p.group, []);
    groups.get(p.group).push(p);
  }
  select.replaceChildren(...[...groups].map(([g, ps]) => {
    const og = el("optgroup", { label: g });
    og.append(...ps.map((p) => Object.assign(new Option(patchName(p), p.id), { title: p.description })));
    return og;
  }));
  return patches;
}

/** Similarity of two names in [0, 1] (difflib's ratio: matched characters over both lengths). */
export function similarity(a, b) {
  a = a.toLowerCase();
  b = b.toLowerCase();
  const match = (s, t) => {
    if (!s.length || !t.length) return 0;
    // the longest common block, then the same on each side of it
    let best = 0, bi = 0, bj = 0;
    for (let i = 0; i < s.length; i++) {
      for (let j = 0; j < t.length; j++) {
        let k = 0;
        while (i + k < s.length && j + k < t.length && s[i + k] === t[j + k]) k++;
        if (k > best) { best = k; bi = i; bj = j; }
      }
    }
    if (!best) return 0;
    return best + match(s.slice(0, bi), t.slice(0, bj)) + match(s.slice(bi + best), t.slice(bj + best));
  };
  return (2 * match(a, b)) / (a.length + b.length || 1);
}

/** The known patch closest to a name, or null when nothing is close. */
export function closest(name, patches) {
  let best = null, score = 0;
  for (const p of patches) {
    const s = Math.max(similarity(name, p.id), similarity(name, p.title));
    if (s > score) { score = s; best = p; }
  }
  return score >= 0.5 ? best : null;
}

/** The page for a ?patch= that names no patch: every patch, the closest one first. */
export function showUnknownPatch(name, patches) {
  const guess = closest(name, patches);
  const link = (p) => {
    const url = new URL(location.origin + location.pathname);
    url.searchParams.set("patch", p.id);
    return el("a", { href: url.toString(), className: p === guess ? "suggested" : "" },
              `${p.id}`, el("span", { className: "muted" }, ` — ${patchName(p)}`));
  };
  const box = $("#chooser");
  box.replaceChildren(
    el("h2", {}, `There is no patch called “${name}”.`),
    guess ? el("p", { className: "suggestion" }, "Did you mean ", link(guess), "?") : null,
    el("p", {}, `All ${patches.length} patches:`),
    el("ul", {}, ...patches.map((p) => el("li", {}, link(p)))),
  );
  box.hidden = false;
  $("#conn").textContent = "no session: choose a patch";
  $("#conn").className = "badge bad";
}
