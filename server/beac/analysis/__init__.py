"""Results worked out from runs: metrics, cycles, the thesis's Appendix V."""
