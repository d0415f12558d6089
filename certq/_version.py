"""The version of certq, written into saved files so that a reader can tell what made them."""

VERSION = "0.1.0"
