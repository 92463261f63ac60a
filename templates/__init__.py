"""Jinja2 templates of the LIGGGHTS decks (shipped as package data of liggghts_driver)."""
