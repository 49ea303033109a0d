"""The shared server's RSS after the whole suite (every attack it took, and the
schemathesis run) is within a stated bound of its RSS before."""

from __future__ import annotations

from typing import Any

from secutil import RSS_BOUND_MB


def test_rss_after_the_suite_is_within_the_bound(shared: Any) -> None:
    assert shared.server.healthy(), "the shared server no longer answers /healthz"
    after = shared.server.rss_mb()
    before = shared.rss_before_mb
    print(f"shared server RSS: {before:.0f} MB before, {after:.0f} MB after")
    assert after - before <= RSS_BOUND_MB, \
        f"RSS grew from {before:.0f} to {after:.0f} MB (bound +{RSS_BOUND_MB:.0f} MB)"
