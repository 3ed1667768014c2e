"""neuro_mrac: online neuro-adaptive model-reference control (Mehrabian & Menhaj, 2008)."""

__version__ = "0.1.0"
