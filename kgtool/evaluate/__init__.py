"""kgtool.evaluate"""
