<?xml version="1.0"?>
<Model name="x">
</Model>
