"""Autodiff gain tuning for vntsmc_jax."""
