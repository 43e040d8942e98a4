"""kgtool.graph"""
