"""kgtool.embeddings: word-vector tables for the object vocabulary (``kgtool export-glove``).

- :mod:`kgtool.embeddings.config`: :class:`~kgtool.embeddings.config.ExportConfig`, the stage's options
- :mod:`kgtool.embeddings.reader`: one-pass GloVe text reader (.txt, .txt.gz, .zip) keeping only needed lines
- :mod:`kgtool.embeddings.lookup`: the lookup rules (alias, exact, lower, compound, compound-split)
- :mod:`kgtool.embeddings.offline`: the embedded offline source (packaged glove.6B 50-d vectors)
- :mod:`kgtool.embeddings.export`: the stage function, :func:`~kgtool.embeddings.export.export_embeddings`
"""
