"""`dfm2 characterise`: fit a synthetic disturbance field and compare it with the truth
(no simulator).
"""
