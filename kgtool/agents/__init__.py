"""kgtool.agents"""
