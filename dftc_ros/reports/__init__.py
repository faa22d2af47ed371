"""Studies users run with ``dftc report NAME --out DIR`` (one module per report)."""
