"""minesar/nn"""
