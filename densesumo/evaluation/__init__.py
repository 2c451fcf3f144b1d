"""Headless batch evaluation: experiments, runners (local process pool, Ray), reports."""
