"""The shared server's RSS after the whole suite (every attack it took, and the
schemathesis run) is within a stated bound of its RSS before, and no attack made it
balloon on the way."""

from __future__ import annotations

from typing import Any

from secutil import RSS_BOUND_MB, RSS_PEAK_BOUND_MB


def test_rss_after_the_suite_is_within_the_bound(shared: Any) -> None:
    assert shared.server.healthy(), "the shared server no longer answers /healthz"
    after = shared.server.rss_mb()
    before = shared.rss_before_mb
    print(f"shared server RSS: {before:.0f} MB before, {after:.0f} MB after")
    assert after - before <= RSS_BOUND_MB, \
        f"RSS grew from {before:.0f} to {after:.0f} MB (bound +{RSS_BOUND_MB:.0f} MB)"


def test_rss_never_ballooned_during_the_suite(shared: Any) -> None:
    before, peak = shared.rss_before_mb, shared.rss_peak_mb[0]
    print(f"shared server RSS: {before:.0f} MB before, {peak:.0f} MB at the highest")
    assert peak - before <= RSS_PEAK_BOUND_MB, \
        f"RSS reached {peak:.0f} MB from {before:.0f} MB (bound +{RSS_PEAK_BOUND_MB:.0f} MB)"
