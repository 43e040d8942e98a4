"""kgtool.sim"""
