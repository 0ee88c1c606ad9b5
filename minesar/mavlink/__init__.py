"""minesar/mavlink"""
