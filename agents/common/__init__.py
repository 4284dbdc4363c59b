"""Pieces shared by every agent."""
