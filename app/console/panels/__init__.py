"""One module per GUI folder: session, demonstrate, learn, gains, replay."""
