"""kgtool.scenes"""
