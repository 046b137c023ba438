"""Test support code: independent references and small drivers used by several tests."""
