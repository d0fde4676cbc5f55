"""pbasic"""
