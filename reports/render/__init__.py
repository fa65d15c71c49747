"""mirror_neurons.reports.render"""
