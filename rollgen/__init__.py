"""rollgen: symbolic models and generated controllers for multifingered hands with rolling
contact, after Cole, Hauser & Sastry (1987)."""

__version__ = "0.1.0"
