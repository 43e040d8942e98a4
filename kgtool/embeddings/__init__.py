"""kgtool.embeddings: word-vector tables for the object vocabulary (``kgtool export-glove``).

- :mod:`kgtool.embeddings.reader`: one-pass GloVe text reader (.txt, .txt.gz, .zip) keeping only needed lines
- :mod:`kgtool.embeddings.lookup`: the lookup rules (alias, exact, lower, compound, compound-split)
- :mod:`kgtool.embeddings.offline`: the embedded offline source (packaged glove.6B 50-d vectors)
- :mod:`kgtool.embeddings.export`: the stage function, :func:`export_embeddings`
"""

from kgtool.embeddings.export import ExportConfig, ExportResult, cosine_matrix, export_embeddings, load_embeddings

__all__ = ["ExportConfig", "ExportResult", "export_embeddings", "load_embeddings", "cosine_matrix"]
