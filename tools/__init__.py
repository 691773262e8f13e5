"""Scripts that keep the docs true to the code: ``python -m tools.doc_samples`` (sample
outputs) and ``python -m tools.bench_docs`` (benchmark figures)."""
