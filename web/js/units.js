// Volts and physical units, and numbers in words.
//
// The machine's channels are volts; a channel's `per_volt` says what one volt means
// (A1 carries −P_E: its per_volt is negative, and the plots show +P_E).  Each plot shows
// either volts or the physical quantity, and its axis says both: "P_E, psia (1 V = 60 psia)".

import { st } from "./state.js";

export function sign(c) { return c && c.per_volt < 0 ? -1 : 1; }

export function hasUnit(c) { return c && c.unit && c.unit !== "V" && c.unit !== ""; }

/** Factor from the channel's plotted volts (of the physical sign) to what the plot shows. */
export function factor(c, physical) {
  return physical && hasUnit(c) ? Math.abs(c.per_volt) : 1;
}

const UNIT_WORDS = { psi: "psia", "ft*lbf": "ft·lb", degR: "°R", dimensionless: "" };

/** A unit as the thesis writes it: ft², ft/s², psia, ft·lb. */
export function prettyUnit(u) {
  if (!u) return "";
  if (u in UNIT_WORDS) return UNIT_WORDS[u];
  return u.replace(/\s*\*\*\s*2/g, "²").replace(/\s*\*\*\s*3/g, "³")
    .replace(/\s*\*\*\s*-1/g, "⁻¹").replace(/\s*\*\s*/g, "·");
}

export function perVoltText(c) {
  if (!hasUnit(c)) return "";
  return `1 V = ${+Math.abs(c.per_volt).toPrecision(4)} ${prettyUnit(c.unit)}`;
}

/** "P_E, psia (1 V = 60 psia)" or "P_E, V (1 V = 60 psia)". */
export function axisTitle(c, physical) {
  if (!c) return "";
  const label = c.label || c.name;
  if (!hasUnit(c)) return `${label}, V`;
  const unit = physical ? prettyUnit(c.unit) : "V";
  return `${label}, ${unit} (${perVoltText(c)})`;
}

/** A short axis title for a recorder strip: "P_E, psia". */
export function shortTitle(c, physical) {
  const label = c.label || c.name;
  return `${label}, ${physical && hasUnit(c) ? prettyUnit(c.unit) : "V"}`;
}

/** Seconds in words: "0.051 s", "5.1 s", "2 min 14 s", "1 h 3 min". */
export function secondsInWords(s) {
  if (!Number.isFinite(s)) return "—";
  const a = Math.abs(s);
  if (a < 1e-3) return `${(s * 1e6).toPrecision(3)} µs`;
  if (a < 1) return `${+(s * 1000).toPrecision(3)} ms`;
  if (a < 100) return `${+s.toPrecision(3)} s`;
  if (a < 3600) return `${Math.floor(a / 60)} min ${Math.round(a % 60)} s`;
  return `${Math.floor(a / 3600)} h ${Math.round((a % 3600) / 60)} min`;
}

/** When something happened, in both time bases. */
export function whenInWords(tComputer) {
  const at = st.hello?.time_bases?.alpha_t ?? 1;
  const real = at !== 1 ? ` (${secondsInWords(tComputer / at)} of the real machine)` : "";
  return `${secondsInWords(tComputer)} of computer time after RESET${real}`;
}
