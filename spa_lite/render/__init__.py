"""Differentiable rendering: rays from pixels → samplers → trilinear volume lookups → NeuS compositing."""
