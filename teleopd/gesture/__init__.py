"""Dynamic gesture recognition (paper 2): motion images, multi-channel CNN, online recognizer."""
