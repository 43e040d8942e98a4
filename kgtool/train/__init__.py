"""kgtool.train"""
