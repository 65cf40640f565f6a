"""Cross-domain image retrieval with visual attention: saliency, descriptors, index, search."""
