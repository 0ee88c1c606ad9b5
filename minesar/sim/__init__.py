"""minesar/sim"""
