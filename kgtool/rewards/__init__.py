"""kgtool.rewards"""
