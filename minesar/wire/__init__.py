"""minesar/wire"""
