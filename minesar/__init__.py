"""minesar"""
