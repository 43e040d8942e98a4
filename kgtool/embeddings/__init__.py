"""kgtool.embeddings"""
