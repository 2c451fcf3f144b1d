"""Baseline controllers: scripted gap seeking, MPC(s, c_f, c_m) and the rule-based (SUMO-driven) ego."""
