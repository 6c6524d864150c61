"""The paper's corrective baselines around Vanilla State Flow: a learned inverse-dynamics model, and the
Guidance, Projection (DDAT's state-only projection) and Tracker methods built on it and on Φ's one-step f."""
